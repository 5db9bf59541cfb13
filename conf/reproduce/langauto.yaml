# Opt-in: the study's closed loop on the LangAuto-sized benchmark tracks (conf/benchmark: 16 / 16 / 32 routes) instead
# of the first routes of the embedded tiny / short suites. Merged over default.yaml (`python -m lad_drive.reproduce
# --config langauto`). Every route of each track, for every row and seed: far beyond the default study's 2-hour
# budget on 2 cores (the closed loop is its main cost), so it is meant for a bigger machine or several sittings (the
# driver resumes). The tracks' route ids do not depend on the run's seed, so the seeds' results files pair route by
# route (`lad-eval summarize --compare`). make train and the default study are unchanged.
name: langauto
suites: [langauto_tiny, langauto_short]   # add langauto_long (32 routes of 500-1000 m) if the budget allows
closed_loop_routes: {}                    # every route of each track
command: "python -m lad_drive.reproduce --config langauto"
output_subdir: reproduce_langauto
results_doc: outputs/reproduce_langauto/results.md
figures_subdir: outputs/reproduce_langauto/figures
