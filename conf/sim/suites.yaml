# Seeded route suites (LangAuto-like tracks by route length) and the instruction-following family.
# `modules` ranges count road pieces; lengths are checked after the route is built.
tiny:
  num_routes: 8
  length_m: [50.0, 150.0]
  modules: [1, 2]
  traffic_density: [0.4, 1.0]
short:
  num_routes: 8
  length_m: [150.0, 500.0]
  modules: [3, 6]
  traffic_density: [0.4, 1.0]
long:
  num_routes: 8
  length_m: [500.0, 1000.0]
  modules: [8, 14]
  traffic_density: [0.4, 1.0]
# Training routes (`lad-data synth` default): tiny-sized, from a seed stream disjoint from every evaluation suite's.
train:
  num_routes: 40
  length_m: [50.0, 150.0]
  modules: [1, 2]
  traffic_density: [0.4, 1.0]
# Triplets of routes: the same 4-way intersection, same traffic, instructed left / straight / right.
crossroads:
  num_routes: 9
  length_m: [50.0, 150.0]
  modules: [1, 1]
  traffic_density: [0.3, 0.6]
piece_weights:               # how often each road piece is drawn
  straight: 0.35
  intersection: 0.3
  tjunction: 0.15
  roundabout: 0.2
straight:
  length_m: [45.0, 90.0]
  lanes: [1, 3]
  lane_change_prob: 0.6
traffic_light_prob: 0.5      # 4-way intersections with traffic lights (Turn-03 instructions, red-light infractions)
towns: [1, 2, 3, 4, 5, 6, 7, 10]   # labels only (LMDrive town ids); the geometry comes from the pieces
weathers: [0, 20]                  # inclusive range of LMDrive weather ids
distance_variant_prob: 0.5         # "-dis" instructions (with [x] metres) instead of the plain ones
instruction_lead_m: [15.0, 25.0]   # a manoeuvre instruction starts this far before the manoeuvre (uniform)
instruction_tail_m: 6.0            # ... and ends this far after it
max_attempts: 50                   # re-draws when pieces would overlap earlier ones
min_segment_frames: 32             # LMDrive clips are at least 32 frames
