# Cityscapes' 19 evaluation classes in CamVid's 11 SegNet classes, following how SegNet grouped
# CamVid's 32 original classes into 11 (e.g. Building = building, wall, bridge, tunnel; SignSymbol
# = signs and traffic lights; Car = cars, trucks, buses, trains; Bicyclist = bicyclists and
# motorcyclists with their machines). Terrain has no honest counterpart: grass and soil are split
# between CamVid's tree (VegetationMisc) and its void, so terrain is void.
source: cityscapes
target: camvid
map:
  road: road
  sidewalk: pavement
  building: building
  wall: building
  fence: fence
  pole: pole
  traffic_light: sign_symbol
  traffic_sign: sign_symbol
  vegetation: tree
  terrain: void
  sky: sky
  person: pedestrian
  rider: bicyclist
  car: car
  truck: car
  bus: car
  train: car
  motorcycle: bicyclist
  bicycle: bicyclist
