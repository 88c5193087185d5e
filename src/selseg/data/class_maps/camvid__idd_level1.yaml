# CamVid's 11 SegNet classes in IDD's level-1 table (IDD Lite): every CamVid class lands in the
# IDD group that holds it in IDD's own label hierarchy (level 3 -> level 1).
source: camvid
target: idd_level1
map:
  sky: sky
  building: far_objects        # IDD: building, bridge, tunnel
  pole: roadside_objects       # IDD: pole, polegroup
  road: drivable
  pavement: non_drivable       # IDD: sidewalk (curbs are roadside objects in IDD; CamVid has none)
  tree: far_objects            # IDD: vegetation
  sign_symbol: roadside_objects  # IDD: traffic sign, traffic light, billboard
  fence: roadside_objects      # IDD: fence, wall, guard rail
  car: vehicles
  pedestrian: living_things    # IDD: person, animal
  bicyclist: living_things     # CamVid labels rider and bicycle as one; IDD splits them (rider: living
                               # things, bicycle: vehicles): the rider is most of its pixels
