"""The study driver's contracts: which runs, which exact commands, how results become mean ± std tables."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lad_drive.errors import ConfigError
from lad_drive.reproduce import plan as P
from lad_drive.reproduce.__main__ import main as reproduce_main
from lad_drive.reproduce.aggregate import aggregate, markdown_table, mean_std, run_metrics
from lad_drive.reproduce.config import load_study_config
from lad_drive.reproduce.report import BEGIN, END, render_block, write_results_doc

REPO = Path(__file__).resolve().parents[1]


def test_default_study_is_tables_3_and_4_over_three_seeds():
    cfg = load_study_config()
    runs = P.plan_runs(cfg)
    assert [r[0] for r in cfg.tables.table3.rows] == ["table3_baseline", "table3_diffusion", "table3_lat",
                                                      "table3_ego", "table3_lat_ego", "table3_lat_long_ego"]
    assert [r[0] for r in cfg.tables.table4.rows][-1] == "table4_d4096_bypass"
    assert len(runs) == 11 * 3 and {r.seed for r in runs} == {1, 2, 3}
    assert list(cfg.suites) == ["tiny", "short"]


def test_a_row_that_is_the_same_model_as_another_shares_its_run():
    """table4_d128 is table3_lat_ego (the tiny default decoder): 33 table cells, 30 trained models."""
    cfg = load_study_config()
    rows = P.plan_runs(cfg)
    d128 = next(r for r in rows if r.experiment == "table4_d128")
    assert d128.name == "table3_lat_ego_s1" and d128.source == "table3_lat_ego"
    assert len(P.unique_runs(rows)) == 10 * 3
    assert "experiment=table3_lat_ego" in P.train_command(cfg, Path("/study"), d128)


def test_rows_whose_action_head_never_trains_report_no_action_metrics(tmp_path):
    """λ_action = 0 in every stage (the regression baseline): accuracy/ECE of an untrained head would mislead."""
    run = P.StudyRun("table3", "table3_baseline", "Baseline", 1)
    out = P.openloop_path(tmp_path, run)
    out.parent.mkdir(parents=True)
    out.write_text(json.dumps({"metrics": {"ade": 1.0, "action_accuracy": 0.0, "ece": 0.2}}))
    resolved = P.run_dir(tmp_path, run) / "resolved_config.yaml"
    resolved.write_text("training:\n  curriculum:\n    stages:\n    - {name: regression, lambda_action: 0.0}\n")
    metrics = run_metrics(tmp_path, run, [])
    assert metrics["ADE (m)"] == 1.0 and metrics["action acc"] is None and metrics["ECE"] is None
    resolved.write_text("training:\n  curriculum:\n    stages:\n    - {name: s2, lambda_action: 1.0}\n")
    assert run_metrics(tmp_path, run, [])["action acc"] == 0.0


def test_quick_variant_replaces_rows_and_seeds_instead_of_adding_to_them():
    cfg = load_study_config("quick")
    assert len(P.plan_runs(cfg)) == 5 and list(cfg.seeds) == [1]


def test_bad_study_input_is_a_one_line_config_error():
    with pytest.raises(ConfigError, match="not found"):
        load_study_config("no_such_study")
    with pytest.raises(ConfigError, match="not in conf/experiment"):
        load_study_config("default", ["tables.table3.rows=[[table3_nope,x]]"])
    with pytest.raises(ConfigError, match="multiple of 3"):
        load_study_config("default", ["multimodal.num_routes=4"])
    # The study config is typed (lad_drive/schemas/reproduce.py): a misspelt key or a wrong type names the key.
    with pytest.raises(ConfigError, match=r"Key 'seed' not in 'StudyConfig' \(key seed\)"):
        load_study_config("default", ["seed=[1]"])
    with pytest.raises(ConfigError, match=r"converted to Integer \(key multimodal\.num_routes\)"):
        load_study_config("default", ["multimodal.num_routes=nine"])


def test_every_run_shares_one_dataset_and_row_overrides_win(tmp_path):
    cfg = load_study_config("quick")
    baseline = next(r for r in P.plan_runs(cfg) if r.experiment == "table3_baseline")
    argv = P.train_command(cfg, tmp_path, baseline)
    assert argv[:4] == ["lad-train", "experiment=table3_baseline", "seed=1", "run_name=table3_baseline_s1"]
    # Data seeds are pinned (not the run seed) and the data folder is the study's: one dataset for all runs.
    assert {"data.generate.seed=0", "data.pack.seed=0", "data.anchors.seed=0"} <= set(argv)
    assert f"paths.data_dir={tmp_path / 'data'}" in argv
    curriculum = [a for a in argv if a.startswith("training.curriculum.stages=")]
    assert curriculum == ["training.curriculum.stages=[{name:regression,start_epoch:0,lambda_action:0.0}]"]
    data_argv = P.data_command(cfg, tmp_path)
    assert "pipeline.stages=[data,pretrain_encoder]" in data_argv and "data.generate.num_routes=8" in data_argv


def test_closed_loop_command_carries_the_rows_agent_settings(tmp_path):
    cfg = load_study_config()
    run = P.StudyRun("table3", "table3_baseline", "Baseline", 2)
    argv = P.closed_loop_command(cfg, tmp_path, run, "short",
                                 {"controller": {"turn_pid": {"k_p": 1.25, "window": 40}}})
    assert argv[:2] == ["lad-eval", "closed-loop"]
    assert argv[argv.index("--seed") + 1] == "2" and argv[argv.index("--suite") + 1] == "short"
    assert "--max-routes" not in argv  # every route of the suite: rows pair route by route
    assert argv[argv.index("--workers") + 1] == "2"  # routes in parallel processes (results independent of it)
    assert argv[-3:-1] == ["controller.turn_pid.k_p=1.25", "controller.turn_pid.window=40"]
    # The study's per-route cut comes last, so a row's own agent section cannot undo it.
    assert argv[-1] == "closed_loop.max_ticks=2000"
    first_two = P.closed_loop_command(load_study_config("default", ["closed_loop_routes={short: 2}"]), tmp_path, run,
                                      "short")
    assert first_two[first_two.index("--max-routes") + 1] == "2"
    uncut = P.closed_loop_command(load_study_config("default", ["closed_loop_max_ticks=null"]), tmp_path, run, "tiny")
    assert not any(a.startswith("closed_loop.max_ticks") for a in uncut)
    assert P.agent_overrides({"sensors": {"order": [1, 2]}}) == ["sensors.order=[1, 2]"]


def test_table_4_drives_only_the_suites_it_names():
    """The closed loop is the study's cost: Table 4's rows drive tiny only (``table_suites``), Table 3's every suite."""
    cfg = load_study_config()
    assert P.suites_for(cfg, "table3") == ["tiny", "short"] and P.suites_for(cfg, "table4") == ["tiny"]
    assert P.suites_for(load_study_config("default", ["table_suites.table4=[short,tiny]"]), "table4") == ["tiny", "short"]


def test_multirun_equivalent_sweeps_every_row_and_seed():
    line = P.multirun_command(load_study_config())
    assert line.startswith("lad-train -m experiment=table3_baseline,table3_diffusion,")
    assert "seed=1,2,3" in line and "table4_d4096_bypass" in line


def _fake_results(study_dir: Path, run: P.StudyRun, ade: float, ds: float | None) -> None:
    ol = P.openloop_path(study_dir, run)
    ol.parent.mkdir(parents=True, exist_ok=True)
    ol.write_text(json.dumps({"metrics": {"ade": ade, "fde": 2 * ade, "l2_avg": ade, "min_ade": ade / 2,
                                          "action_accuracy": 0.5, "ece": float("nan")}}))
    if ds is not None:
        cl = P.closed_loop_path(study_dir, run, "tiny")
        cl.parent.mkdir(parents=True, exist_ok=True)
        cl.write_text(json.dumps({"labels": ["Avg. driving score", "Avg. route completion",
                                             "Avg. infraction penalty"], "values": [ds, 80.0, 0.5]}))


def test_results_aggregate_to_mean_and_sample_std_per_row(tmp_path):
    cfg = load_study_config("quick", ["seeds=[1,2]", "suites=[tiny]"])
    runs = P.plan_runs(cfg)
    for run in runs:
        _fake_results(tmp_path, run, ade=1.0 + run.seed, ds=None if run.seed == 2 else 40.0)
    per_run = {r.name: run_metrics(tmp_path, r, ["tiny"]) for r in runs}
    tables = aggregate(cfg, runs, per_run)
    row = tables["table3"]["rows"][0]
    assert row["cells"]["ADE (m)"] == pytest.approx([2.5, 0.7071, 2], abs=1e-4)  # seeds 1, 2 -> ADE 2, 3
    assert row["cells"]["tiny DS"] == [40.0, 0.0, 1]  # seed 2 has no closed-loop file: n = 1
    assert row["cells"]["ECE"] == [None, None, 0]     # NaN counts as missing
    text = markdown_table(tables["table3"])
    assert "| 2.500 ± 0.707 |" in text and "| – |" in text
    assert "| 40.000 |" in text  # one seed has no spread to show
    assert mean_std([None, None]) == (None, None, 0)


def test_report_replaces_only_the_marked_block(tmp_path):
    doc = tmp_path / "results.md"
    doc.write_text(f"# intro\n\n{BEGIN}\nold\n{END}\n\n## prose kept\n")
    meta = {"study": "quick", "seeds": [1], "suites": ["tiny"], "command": "make reproduce QUICK=1",
            "commit": "abc123", "machine": {"platform": "Linux", "cpu_count": "2", "python": "3.11",
                                             "torch": "2"}, "finished": "now", "wall_minutes": 3.0}
    table = {"title": "Table 3", "columns": ["ADE (m)"],
             "rows": [{"experiment": "e", "label": "row", "seeds": [1], "cells": {"ADE (m)": [1.0, 0.0, 1]}}]}
    write_results_doc(doc, render_block({"table3": table}, meta, {"anchors": "results/anchors.png"}, ["x failed"]))
    text = doc.read_text()
    assert "old" not in text and "## prose kept" in text and "not LangAuto" in text
    assert "`make reproduce QUICK=1`" in text and "`abc123`" in text and "2 CPUs" in text
    assert "![anchors](results/anchors.png)" in text and "* x failed" in text
    with pytest.raises(ConfigError, match="markers"):
        (tmp_path / "plain.md").write_text("no markers")
        write_results_doc(tmp_path / "plain.md", "block")
    # A page that does not exist yet (the QUICK study writes its own under outputs/) is created.
    fresh = write_results_doc(tmp_path / "quick" / "results.md", "quick block")
    assert "quick block" in fresh.read_text() and BEGIN in fresh.read_text()


def test_quick_study_never_touches_the_full_studys_runs_or_page():
    """Same run names, other schedules: QUICK must not reuse (or overwrite) the full study's outputs."""
    full, quick = load_study_config(), load_study_config("quick")
    assert quick.output_subdir != full.output_subdir
    assert quick.results_doc != full.results_doc and quick.figures_subdir != full.figures_subdir


def test_the_shipped_results_page_is_a_fillable_template():
    text = (REPO / "docs" / "results.md").read_text()
    assert BEGIN in text and END in text and "not LangAuto" in text and "lad-train -m" in text


def test_cli_dry_run_prints_every_step_and_bad_input_exits_2(tmp_path, capsys):
    assert reproduce_main(["--config", "quick", "--dry-run", "--study-dir", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    # data + feature cache + the expert on the one (suite, seed) + crossroads synth + pack, then per trained model
    # (5 rows, table4_d128 shares table3_lat_ego's): train (on the cached encoder tokens), open loop, intent, one
    # closed-loop suite.
    assert len(lines) == 5 + 4 * 4
    assert lines[0].startswith("lad-train experiment=tiny") and lines[1].startswith("lad-data cache-features")
    assert lines[2].startswith(f"lad-eval expert --suite tiny --seed 1 --out {tmp_path / 'expert' / 'tiny_seed1.json'}")
    assert lines[3].startswith("lad-data synth")
    assert f"data.features_dir={tmp_path / 'data' / 'embedded' / 'features'}" in lines[5]
    assert "'pipeline.stages=[intent]'" in lines[7] and "run_name=table3_baseline_s1" in lines[7]
    assert reproduce_main(["--config", "nope"]) == 2
    assert "reproduce: error: study config 'nope' not found" in capsys.readouterr().err


def test_the_quick_training_commands_compose_with_hydra(lad_env):
    """The overrides the driver passes to lad-train are valid Hydra (checked by composing, not by training)."""
    from lad_drive.config import compose

    cfg = load_study_config("quick")
    for run in P.plan_runs(cfg):
        composed = compose(P.train_command(cfg, lad_env, run)[1:])
        assert composed.run_name == run.name and composed.data.anchors.seed == 0
        assert str(composed.paths.data_dir) == str(lad_env / "data") and composed.trainer.max_epochs == 2
        stages = [s.name for s in composed.training.curriculum.stages]
        assert stages == (["regression"] if run.experiment == "table3_baseline"
                          else ["spatial_grounding", "semantic_alignment"])
    assert compose(P.data_command(cfg, lad_env)[1:]).pipeline.stages == ["data", "pretrain_encoder"]


def test_the_langauto_study_drives_every_route_of_the_langauto_sized_tracks(tmp_path):
    """Opt-in (`--config langauto`): the default study and make train keep the embedded tiny / short suites."""
    cfg, default = load_study_config("langauto"), load_study_config()
    assert list(cfg.suites) == ["langauto_tiny", "langauto_short"] and list(default.suites) == ["tiny", "short"]
    run = P.StudyRun("table3", "table3_lat_ego", "LAD-Drive", 2)
    argv = P.closed_loop_command(cfg, tmp_path, run, "langauto_tiny")
    assert argv[argv.index("--suite") + 1] == "langauto_tiny" and "--max-routes" not in argv
    assert cfg.output_subdir != default.output_subdir and cfg.results_doc != default.results_doc


def _route_file(path: Path, completions: dict[str, float]) -> None:
    from lad_drive.eval.leaderboard import RouteOutcome, results_document, route_record, write_results

    records = [route_record(RouteOutcome(route, i, 100.0, rc, rc >= 100.0))
               for i, (route, rc) in enumerate(completions.items())]
    path.parent.mkdir(parents=True, exist_ok=True)
    write_results(path, results_document(records, total_routes=len(records)))


def test_each_row_pairs_with_the_reference_over_every_seeds_routes_and_the_expert_is_the_ceiling(tmp_path):
    """The closed loop decides by routes, not by seeds: a row's difference to LAD-Drive pools the routes of every
    seed (each seed drives its own), with a bootstrap interval; the expert's row sits under the models'."""
    cfg = load_study_config("quick", ["seeds=[1,2]", "paired_reference=table3_lat_ego"])
    runs = P.plan_runs(cfg)
    for run in runs:
        # Every row completes 10 points more of each route than LAD-Drive, on 3 routes per seed.
        bonus = 0.0 if run.source == "table3_lat_ego" else 10.0
        _route_file(P.closed_loop_path(tmp_path, run, "tiny"),
                    {f"tiny_{run.seed}_{k}": 50.0 + 10 * k + bonus for k in range(3)})
        (P.intent_path(tmp_path, run).parent).mkdir(parents=True, exist_ok=True)
        P.intent_path(tmp_path, run).write_text(json.dumps({"counterfactual_spread_m": 4.0,
                                                            "instruction_flip_rate": 0.9}))
    for seed in (1, 2):
        _route_file(P.expert_path(tmp_path, "tiny", seed), {f"tiny_{seed}_{k}": 100.0 for k in range(3)})
    per_run = {r.name: run_metrics(tmp_path, r, ["tiny"]) for r in runs}
    tables = aggregate(cfg, runs, per_run, tmp_path)
    rows = {row["experiment"]: row for row in tables["table3"]["rows"]}
    assert rows["expert"]["cells"]["tiny DS"] == [100.0, 0.0, 2] and rows["expert"]["cells"]["ADE (m)"][2] == 0
    assert rows["table3_lat_ego"]["cells"]["spread (m)"] == [4.0, 0.0, 2]
    paired = {entry["experiment"]: entry for entry in tables["table3"]["paired"]}
    assert set(paired) == {"table3_baseline", "table3_diffusion"}  # every row but the reference
    baseline = paired["table3_baseline"]["suites"]["tiny"]
    assert baseline["routes"] == 6 and baseline["RC"]["mean_difference"] == pytest.approx(10.0)
    assert baseline["RC"]["ci95"] == pytest.approx([10.0, 10.0])
    # Table 4 shows LAD-Drive as its d = 128 row (same_as): it pairs against the same run, not with itself.
    assert [entry["experiment"] for entry in tables["table4"]["paired"]] == ["table4_d4096_bypass"]
    assert tables["table4"]["paired"][0]["suites"]["tiny"]["routes"] == 6
    text = render_block(tables, {"study": "quick", "seeds": [1, 2], "suites": ["tiny"], "command": "c", "commit": "x",
                                 "machine": {"platform": "p", "cpu_count": "2", "python": "3", "torch": "2"},
                                 "finished": "now", "wall_minutes": 1.0}, {}, [])
    assert "| Privileged expert (ceiling, same routes) | `expert` | 2 |" in text
    assert "Paired against `table3_lat_ego`" in text and "| 6 | " in text and "**+10.0 [+10.0, +10.0]**" in text


def test_a_row_without_lateral_conditioning_reports_no_metrics_of_its_unsupervised_action_head(tmp_path):
    run = P.StudyRun("table3", "table3_diffusion", "Diffusion", 1)
    _fake_results(tmp_path, run, ade=1.0, ds=None)
    P.intent_path(tmp_path, run).write_text(json.dumps({"counterfactual_spread_m": 0.0,
                                                        "instruction_flip_rate": 0.3}))
    resolved = P.run_dir(tmp_path, run) / "resolved_config.yaml"
    resolved.write_text("model:\n  kind: diffusion\n  diffusion:\n    state_intent: {use_lateral: false}\n"
                        "training:\n  curriculum:\n    stages:\n    - {name: s, lambda_action: 1.0}\n")
    metrics = run_metrics(tmp_path, run, [])
    assert metrics["action acc"] is None and metrics["flip rate"] is None and metrics["spread (m)"] == 0.0


def test_report_only_aggregates_the_finished_runs_and_lists_the_others(tmp_path, monkeypatch):
    """A study finished in several sittings: `--report-only` runs nothing, fills the page from what exists."""
    from lad_drive.reproduce import steps as S
    from lad_drive.reproduce.driver import run_study

    monkeypatch.setattr(S, "run_step", lambda step: pytest.fail(f"report-only ran {step.what}"))
    doc = tmp_path / "results.md"
    cfg = load_study_config("quick", [f"results_doc={doc}", f"figures_subdir={tmp_path / 'figures'}"])
    finished = P.plan_runs(cfg)[0]
    _fake_results(tmp_path / "study", finished, ade=1.5, ds=40.0)
    P.checkpoint_path(tmp_path / "study", finished).parent.mkdir(parents=True)
    P.checkpoint_path(tmp_path / "study", finished).write_bytes(b"")
    summary = run_study(cfg, study_dir=tmp_path / "study", report_only=True)
    assert summary["tables"]["table3"]["rows"][0]["cells"]["ADE (m)"] == [1.5, 0.0, 1]
    assert summary["tables"]["table3"]["rows"][1]["cells"]["ADE (m)"][2] == 0
    assert any(f.startswith("not run yet") and "table3_diffusion_s1" in f for f in summary["failures"])
    assert "`--report-only`" in doc.read_text()


def test_a_sitting_runs_some_tables_and_keeps_the_others_from_an_earlier_summary(tmp_path, monkeypatch):
    """The study in sittings: `only_tables=[table4] previous_summary=...` trains and reports Table 4 (its d = 128
    row still trains LAD-Drive's run, which Table 3 shows) and keeps Table 3, labelled with its own sitting."""
    from lad_drive.reproduce import steps as S
    from lad_drive.reproduce.driver import run_study

    monkeypatch.setattr(S, "run_step", lambda step: pytest.fail(f"report-only ran {step.what}"))
    earlier = {"meta": {"commit": "abc123", "finished": "yesterday", "wall_minutes": 95.0,
                        "machine": {"cpu_count": "2", "platform": "Linux"}},
               "tables": {"table3": {"title": "Table 3 (earlier)", "columns": ["ADE (m)"],
                                     "rows": [{"experiment": "table3_baseline", "label": "Baseline", "seeds": [1],
                                               "cells": {"ADE (m)": [2.0, 0.0, 1]}}], "paired": []}},
               "per_run": {"table3_baseline_s1": {"ADE (m)": 2.0}},
               "failures": ["not run yet (report of the finished steps only): train table4_d4096_bypass_s1",
                            "closed loop short table3_baseline_s1 (log: x)"],
               "figures": {}}
    (tmp_path / "earlier.json").write_text(json.dumps(earlier))
    doc = tmp_path / "results.md"
    cfg = load_study_config("quick", [f"results_doc={doc}", f"figures_subdir={tmp_path / 'figures'}",
                                      "only_tables=[table4]", f"previous_summary={tmp_path / 'earlier.json'}"])
    assert {run.name for run in P.unique_runs(P.plan_runs(cfg))} == {"table3_lat_ego_s1", "table4_d4096_bypass_s1"}
    summary = run_study(cfg, study_dir=tmp_path / "study", report_only=True)
    assert list(summary["tables"]) == ["table3", "table4"] and summary["kept_tables"] == ["table3"]
    assert summary["tables"]["table3"]["provenance"]["commit"] == "abc123"
    assert summary["per_run"]["table3_baseline_s1"] == {"ADE (m)": 2.0}
    assert "(earlier sitting) closed loop short table3_baseline_s1 (log: x)" in summary["failures"]
    assert not any("train table4_d4096_bypass_s1" in f and "earlier" in f for f in summary["failures"])
    text = doc.read_text()
    assert "Kept from an earlier sitting (`previous_summary`): commit `abc123`" in text and "95.0 min" in text
    assert text.index("Table 3 (earlier)") < text.index("### Table 4")
    with pytest.raises(ConfigError, match="only_tables names \\['table9'\\]"):
        P.plan_runs(load_study_config("quick", ["only_tables=[table9]"]))
