# Cityscapes' 19 evaluation classes in IDD's level-1 table, by IDD's own hierarchy (its label
# table gives each IDD class its Cityscapes counterpart).
source: cityscapes
target: idd_level1
map:
  road: drivable
  sidewalk: non_drivable
  building: far_objects
  wall: roadside_objects
  fence: roadside_objects
  pole: roadside_objects
  traffic_light: roadside_objects
  traffic_sign: roadside_objects
  vegetation: far_objects
  terrain: non_drivable        # IDD's non-drivable fallback (its Cityscapes counterpart is terrain)
  sky: sky
  person: living_things
  rider: living_things
  car: vehicles
  truck: vehicles
  bus: vehicles
  train: vehicles
  motorcycle: vehicles
  bicycle: vehicles
