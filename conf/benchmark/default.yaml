# Opt-in benchmark tracks of the embedded world (issue 14; lad_drive/sim/benchmark.py, docs/embedded_world.md).
# Not part of the default sim tree: `make train` drives `sim.suites.tiny` as before, and no default route, data file
# or score changes. A track is a seeded, versioned list of routes: its routes depend on `seed` and `version`, never
# on a run's seed, so runs with different model seeds drive the same routes (same route ids) and pair in
# `lad-eval summarize --compare`. `lad-eval closed-loop --suite <track>` drives one.
version: 1                     # bump when a track's routes change; it is part of every route id
seed: 2026                     # the tracks' route seed
conflict_speed_mps: 6.5        # a crossing starts so that it reaches the route when a car at this speed would
                               # (the expert's cruise speed): a car that does not slow down meets it
tracks:
  # LangAuto's route counts (LMDrive benchmark_{tiny,short,long}.xml: 16 / 16 / 32) on the embedded suites' lengths.
  langauto_tiny: {base: tiny, num_routes: 16}
  langauto_short: {base: short, num_routes: 16}
  langauto_long: {base: long, num_routes: 32}
  # LangAuto-Notice: the tiny routes with pedestrians / cyclists crossing and a notice before each.
  notice: {base: tiny, num_routes: 16, crossings: true, notices: true}
  # Misleading instructions (LMDrive's agent): the tiny routes, scored as usual, with `misleading` below.
  misleading: {base: tiny, num_routes: 16, misleading: true}
misleading:
  probability: 0.2             # on an instruction change, give a misleading instruction with this probability ...
  steps: 20                    # ... for this many observations (world ticks of 0.1 s)
crossings:
  per_route: [1, 2]            # crossing events per route (uniform, inclusive)
  cyclist_prob: 0.35           # a crossing is a cyclist with this probability, else a pedestrian
  min_s_m: 20.0                # not before this route arc length ...
  end_margin_m: 15.0           # ... nor this close to the route end
  junction_clearance_m: 8.0    # nor this close to a junction or roundabout (Scenario3: mid-block crossings)
  min_spacing_m: 25.0          # two crossings of a route at least this far apart (else the second is dropped)
  pedestrian: {speed_mps: [1.2, 1.8], start_offset_m: 6.0, length_m: 0.5, width_m: 0.6, height_m: 1.8,
               colour: [250, 120, 200]}
  cyclist: {speed_mps: [3.5, 5.0], start_offset_m: 8.0, length_m: 1.8, width_m: 0.7, height_m: 1.7,
            colour: [250, 240, 60]}
notice:
  before_trigger_m: 5.0        # the notice comes this far (route arc length) before the crossing starts ...
  ticks: 30                    # ... and is shown for this many ticks
