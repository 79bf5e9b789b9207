"""The validation report: its quick run end to end (simulator), its command line, and its text helpers."""

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import subprocess_env

ROOT = Path(__file__).resolve().parents[1]
ENV = subprocess_env()


def report(*args, timeout):
    return subprocess.run([sys.executable, "-m", "validation.report", *args], cwd=ROOT, env=ENV, capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL)


def git_status():
    return subprocess.run(["git", "status", "--porcelain"], cwd=ROOT, capture_output=True, text=True).stdout


def headings(md: str) -> set:
    from validation.report.markdown import anchor

    return {anchor(h) for h in re.findall(r"^#+ (.+)$", md, flags=re.M)}


@pytest.mark.slow
def test_report_quick(tmp_path):
    before = git_status()
    # about 25 s on 2 busy cores (two worker processes; 45-75 s before the simulator ran greenlets); the timeout
    # leaves ten times the slower figure, inside the suite's 600 s a test (pyproject.toml)
    # on a GPU --quick is gpu-quick (no quadtree, no time step, larger frames): the simulator's quick sizes are asked
    # for by name there, so that the same sections are checked wherever the suite runs
    sim = __import__("kernels").IS_SIMULATOR
    proc = report(*(["--quick"] if sim else ["--config", "simulator-quick"]), "--out", str(tmp_path), timeout=500)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert git_status() == before  # the run wrote only into --out
    rep = json.loads((tmp_path / "report.json").read_text())
    for key in ("verdicts", "fcl", "sqrt2_over_4", "triangle_truth", "radius_sweep", "work_per_thread", "timing",
                "real_frames"):
        assert key in rep, key
    assert rep["run"]["simulator"] is __import__("kernels").IS_SIMULATOR and rep["run"]["seed"] == 2011
    from validation.report import verdicts as V

    assert len(rep["verdicts"]) >= 20 and all(set(v) == {"claim", "measured", "verdict", "section", "id", "code"}
                                              and v["verdict"] in V.VERDICTS for v in rep["verdicts"])
    said = {v["id"]: v["verdict"] for v in rep["verdicts"]}
    # what the quick sizes cannot decide says so, instead of another verdict than the full run's
    assert said["table1_severe"] == said["table1_local"] == said["table1_good"] == V.UNMEASURED_QUICK
    assert rep["run"]["quick"] and rep["run"]["section_seconds"]
    assert rep["time_step"] and rep["quadtree"]["records"] and rep["step_timing"]["step_ms_median"] > 0
    assert (tmp_path / "final_shapes.npz").exists()
    f = rep["fcl"]
    assert f["compared"] > 0 and f["agree"] + f["misses"] + f["extras"] == f["compared"] and f["unexplained"] == 0
    q = rep["sqrt2_over_4"]
    assert abs(q["edge_edge"] - 0.3536) < 2e-3 and abs(q["vertex_face"] - 0.3536) < 2e-3
    assert abs(q["hypotenuse_edge_edge"] - 0.5) < 2e-3
    # every row informative: each scene of Sections 3 and 4 really collided
    assert all(r["vf_true"] + r["ee_true"] > 0 for r in rep["triangle_truth"])
    assert all(V.had_contact(r) for r in rep["radius_sweep"])
    assert all(r["dev_reference_R"] == 0.35 and r["max_angle_split_deg"] > 0 for r in rep["radius_sweep"])
    assert all(len(r["twin_checked_steps"]) == 2 and r["twin_outside"] == 0 for r in rep["radius_sweep"])
    assert "skipped" not in rep["real_frames"] and rep["real_frames"]["records"]  # the data travels with the repo
    md = (tmp_path / "report.md").read_text()
    assert ("SIMULATOR" in md) is sim
    assert ("the device step (the CUDA simulator) was compared with its float64 twin" in md) is sim
    first_section = re.search(r"^## (.+)$", md, flags=re.M).group(1)
    assert first_section == "Verdicts" and md.index("| claim of the paper |") < md.index("## 1.")
    assert md.count("**Result:") >= len(rep["verdicts"])  # every verdict closes its section
    for target in re.findall(r"\]\((#[^)]+)\)", md):
        assert target in headings(md), f"broken link {target}"
    for png in re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", md):
        assert (tmp_path / png).stat().st_size > 1000, png
    assert "Beyond the paper: the benchmark" in md
    for heading in ("## 7.", "## 8.", "## 9.", "## 10.", "not measured at quick sizes", "by construction"):
        assert heading in md, heading
    assert "(final_shapes_drape-staggered.png)" in md
    if (ROOT / "figures" / "bench.json").exists():
        assert "NVIDIA" in md.split("Beyond the paper")[1].split("## 6.")[0]


def test_report_refuses_bad_arguments_at_once(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    cases = [["--out", str(a_file)], ["--out", str(a_file / "below")], ["--seed", "many"], ["--jobs", "0"],
             ["--config", "huge"], ["--quick", "--config", "simulator"], ["--merge", str(tmp_path / "nowhere")]]
    if __import__("kernels").IS_SIMULATOR:  # a GPU configuration is refused only in the CUDA simulator (a GPU runs it)
        cases += [["--config", "gpu", "--out", str(tmp_path / "gpu")],
                  ["--config", "gpu-extended", "--out", str(tmp_path / "gpu")]]
    if Path("/sys").is_dir():
        cases.append(["--out", "/sys/no-report-here"])  # read-only, even for root
    for args in cases:
        t = time.perf_counter()
        proc = report(*args, timeout=120)  # each refusal takes well under a second
        elapsed = time.perf_counter() - t
        assert proc.returncode == 2, (args, proc.stdout, proc.stderr)
        assert "Traceback" not in proc.stderr and proc.stderr.strip().splitlines()[-1].startswith("python -m "), args
        assert elapsed < 60, (args, elapsed)
        if "gpu" in args[1:2]:  # a gpu configuration on a CPU: one line, saying what to do
            assert proc.stderr.strip().count("\n") == 0 and "--force" in proc.stderr and not proc.stdout, proc.stderr
    assert not list(tmp_path.glob("**/report.json"))


@pytest.mark.skipif(not __import__("kernels").IS_SIMULATOR,
                    reason="what the CUDA simulator says of a GPU configuration: a GPU runs it as asked")
def test_report_takes_a_gpu_configuration_on_a_cpu_only_with_force(tmp_path):
    from validation.report.cli import parse_args, where_line
    from validation.report import config as rc

    args = parse_args(["--config", "gpu", "--force", "--out", str(tmp_path)])
    assert args.force and args.config == "gpu"
    line = where_line(rc.GPU, True)
    assert "--force" in line and "hours" in line and "kept small" not in line
    assert "kept small" not in where_line(rc.SIMULATOR, False)


def test_report_help_and_plan():
    proc = report("--help", timeout=120)
    assert proc.returncode == 0
    for flag in ("--quick", "--out", "--seed", "--config", "--jobs", "--plan", "out/report/", "2011", "figures",
                 "--force", "--merge"):
        assert flag in proc.stdout, flag
    proc = report("--plan", "--config", "gpu", timeout=300)  # imports the kernels, runs nothing
    assert proc.returncode == 0 and "total, wall clock" in proc.stdout and "24000" in proc.stdout, proc.stderr[-2000:]


def test_anchor_and_skip_lines():
    from validation.report.markdown import S_SQRT2, anchor
    from validation.report.render_stored import bench_runs_line, skip_lines
    from validation.report.stored import open_skips

    assert anchor(S_SQRT2) == "#2-the-sqrt24-threshold-fig-9"
    skipped = [{"method": "balanced", "n": 384000, "why": "too slow"}, {"method": "balanced", "n": 1000000, "why": "too slow"},
               {"peer": "warp", "n": 4000, "why": "RuntimeError: no"}, {"peer": "warp", "n": 24000, "why": "RuntimeError: no"},
               {"peer": "warp", "n": 96000, "why": "RuntimeError: no"}]
    lines = skip_lines(skipped)
    assert lines == ["- RuntimeError: no: 3 items (peer warp at n = 4000, 24000, 96000)",
                     "- too slow: 2 items (balanced at n = 384000, 1000000)"]
    runs = [{"date": "d", "scenes": ["curtain"], "radius_over_L": 0.4, "settle_steps": 30, "repeats": 20},
            {"date": "d", "scenes": ["folded"], "radius_over_L": 0.4, "settle_steps": 30, "repeats": 20}]
    assert bench_runs_line(runs, "GPU").count("Stored runs") == 1 and "2 runs: curtain and folded" in \
        bench_runs_line(runs, "GPU")
    assert "medians of 20 runs" in bench_runs_line(runs, "GPU")
    # the records' own repeats, not the last run's: runs of one device differ
    recs = [{"method": "balanced", "scene": "curtain", "n": 384000, "repeats": 5},
            {"peer": "warp", "scene": "curtain", "n": 24000, "repeats": 10}]
    assert "medians of 5 to 10 runs (each record its own count)" in bench_runs_line(runs, "GPU", recs)
    # a skipped item that another run measured is not still skipped; the same n in another scene still is
    runs[0]["skipped"] = [dict(k, scene="curtain") for k in skipped]
    runs[1]["skipped"] = [{"peer": "warp", "scene": "folded", "n": 24000, "why": "RuntimeError: no"}]
    still = open_skips(runs, recs)
    assert len(still) == 4 and {"method": "balanced", "n": 384000, "why": "too slow", "scene": "curtain"} not in still
    assert {"peer": "warp", "n": 24000, "why": "RuntimeError: no", "scene": "curtain"} not in still
    assert {"peer": "warp", "scene": "folded", "n": 24000, "why": "RuntimeError: no"} in still


def test_classify_collisions_counts_own_and_neighbour_catches():
    """A made-up step: one VF collision caught by its own particles, one EE caught only by a neighbour, one
    spring-joined; the check fails when nothing is reported."""
    import numpy as np

    from validation.report.tasks import classify_collisions, one_ring

    class Truth:
        vf = np.array([[0, 0]])
        ee = np.array([[0, 1], [0, 2]])
        edges = np.array([[4, 5], [6, 7], [5, 8]])

    faces = np.array([[1, 2, 3], [4, 5, 9], [6, 7, 10]])
    ring = one_ring(faces, 11)
    springs = {(5, 8)}
    got = classify_collisions([[0, 1], [9, 10]], Truth, faces, springs, ring)
    assert got["far_true"] == 2 and got["far_caught_own"] == 1 and got["far_caught_patch"] == 2
    assert got["false_alarms"] == 0 and got["reported"] == 2
    none = classify_collisions(np.zeros((0, 2)), Truth, faces, springs, ring)
    assert none["far_caught_own"] == 0 and none["far_caught_patch"] == 0


def test_the_sweeps_strain_is_the_runs_largest_without_the_rail():
    # the rail squeezes its own springs towards 30% of their length
    from validation.report import config as rc
    from validation.report.tasks import sweep_task

    from validation.sim import scenes

    made = []

    def kept_curtain(**kw):
        made.append(scenes.curtain(**kw))
        return made[-1]

    run = rc.SceneRun("curtain", "curtain", dict(nx=6, ny=3, close_to=0.3, close_steps=4, dt=1 / 200), 6)
    kept = scenes.SCENES["curtain"]
    scenes.SCENES["curtain"] = kept_curtain
    try:
        rec = sweep_task(run, 0.4)
    finally:
        scenes.SCENES["curtain"] = kept
    assert rec["max_strain"] == max(h["max_strain"] for h in made[0].history)  # the run's largest, not the end's
    assert 0.0 < rec["max_strain"] < 0.3  # every spring read at the end, the rail's among them, says 0.6


def test_the_step_guarantees_sentence_names_every_broken_run():
    from validation.report.render_stored import step_guarantees

    ok = dict(scene="drape", R_over_L=0.4, max_strain=0.084, stretch_limit=0.1, frozen_after_step_10=0,
              end_overlaps_total=0)
    assert step_guarantees([ok, dict(ok, R_over_L=0.5)]).endswith("held in all 2 runs.")
    said = step_guarantees([ok, dict(ok, max_strain=0.149, R_over_L=0.375), dict(ok, frozen_after_step_10=6, R_over_L=0.35),
                            dict(ok, scene="twist", end_overlaps_total=2)])
    assert said.startswith("**") and "broke in 3 of the 4 runs checked" in said
    assert "drape at R/L = 0.375 (strain 0.149 over its limit 0.1)" in said
    assert "drape at R/L = 0.35 (6 particle-steps frozen after step 10)" in said and "twist at R/L = 0.4 (2 end" in said
    assert "0.4 (strain" not in said  # the run that kept them is not named
    assert step_guarantees([dict(ok, max_strain=0.1)]).endswith("held in the one run.")  # the limit itself holds
    old = {k: v for k, v in ok.items() if k not in ("frozen_after_step_10", "end_overlaps_total", "stretch_limit")}
    said = step_guarantees([ok, old])
    assert "held in the one run checked. One stored run predates the count" in said and "held in all" not in said
    assert "broke in the one run checked:** drape at R/L = 0.4 (1 end" in step_guarantees(
        [dict(ok, end_overlaps_total=1), old])
    # a run from before the counts is still held to its strain, against the default limit if it has none
    said = step_guarantees([old, dict(old, max_strain=3.9, R_over_L=0.5)])
    assert ("broke in the one run checked:** drape at R/L = 0.5 (final-state strain 3.9 over its limit 0.1 (assumed: "
            "the run did not record one); freezes and overlaps not counted). One stored run predates" in said)
    said = step_guarantees([dict(old, max_strain=3.9, frozen_total=291)])
    assert "(final-state strain 3.9 over its limit 0.1 (assumed: the run did not record one); 291 particle-steps " \
           "frozen over the whole run, overlaps not counted)" in said
    assert step_guarantees([old]).endswith("none of the runs can be checked. One stored run predates the count of "
                                           "freezes and overlaps: its strain held, the rest is not checked.")
    assert "2 stored runs predate the count of freezes and overlaps: their strain" in step_guarantees([old, old])


def test_a_sweep_run_records_the_steps_freezes_and_overlaps(monkeypatch):
    """sweep_task sums what the step counted: freezes from step 10 on only, overlaps over the whole run."""
    from validation.report import config as rc
    from validation.sim import scenes
    from validation.report.tasks import sweep_task

    real_drape = scenes.SCENES["drape"]

    def counted_drape(**kw):
        cloth = real_drape(**kw)
        real_step = cloth.step

        def step(*a, **k):
            out = real_step(*a, **k)
            k_step = cloth.history[-1]["step"]
            cloth.history[-1].update(frozen=1 + (k_step >= 10), end_overlaps=3 if k_step == 11 else 0)
            return out
        cloth.step = step
        return cloth

    monkeypatch.setitem(scenes.SCENES, "drape", counted_drape)
    rec = sweep_task(rc.SceneRun("drape", "drape", dict(nx=3, ny=6, dt=1 / 200), 12), 0.4)
    assert (rec["frozen_after_step_10"], rec["end_overlaps_total"], rec["stretch_limit"]) == (4, 3, 0.1)


def test_a_sweep_run_compares_its_device_step_with_the_twin(monkeypatch):
    """sweep_task holds two steps to the twin, particle by particle: a device step one particle of which ends 1e-4
    off (about a hundred times its tolerance) is counted, and the sentence names the run."""
    from validation.report import config as rc
    from validation.sim import scenes
    from validation.report.render import twin_agreement
    from validation.report.tasks import sweep_task

    real_drape = scenes.SCENES["drape"]

    def off_by_one_particle(**kw):
        cloth = real_drape(**kw)
        real_step = cloth.step

        def step(*a, **k):
            start, end = real_step(*a, **k)
            end = end.copy()
            end[-1, 2] += 1e-4
            return start, end
        cloth.step = step
        return cloth

    run = rc.SceneRun("drape", "drape", dict(nx=3, ny=6, dt=1 / 200), 12)
    good = sweep_task(run, 0.4)
    assert good["twin_checked_steps"] == [6, 11] and good["twin_outside"] == 0 and good["twin_worst"] < 1
    monkeypatch.setitem(scenes.SCENES, "drape", off_by_one_particle)
    bad = sweep_task(run, 0.4)
    assert bad["twin_outside"] == 2 and bad["twin_worst"] > 10  # one particle at each of the two steps
    said = twin_agreement([good, bad], "the CUDA simulator")
    assert said.startswith("**At 2 steps of each of 2 runs, the device step (the CUDA simulator)")
    assert "it did not match in 1 of them:** drape at R/L = 0.4 (2 particles outside" in said
    assert twin_agreement([good], "x").endswith(f"every particle within it, the worst at {good['twin_worst']:.2g} "
                                                "of its tolerance.")
    large = dict(good, twin_checked_steps=[], twin_worst=None, n=24000)
    assert twin_agreement([good, large], "x").endswith("One run of more than 1000 particles was not compared.")
    assert twin_agreement([large], "x") == ("The device step was not compared with its float64 twin in this run "
                                            "(runs of more than 1000 particles are not).")


def test_a_stored_skip_reason_is_one_plain_line():
    from validation.report.render_stored import skip_lines

    why = "FAILED TypingError: Failed in cuda mode pipeline\n\x1b[1mnon-precise type\x1b[0m\nFile \"x.py\", line 5"
    lines = skip_lines([{"method": "spatial-hash+graph", "n": 24000, "why": why},
                        {"method": "balanced-direct+graph", "n": 96000, "why": why}])
    assert lines == ["- FAILED TypingError: Failed in cuda mode pipeline: 2 items (spatial-hash+graph at n = 24000; "
                     "balanced-direct+graph at n = 96000)"]


def test_stored_cloth_runs_show_their_numbers_still_and_animation(tmp_path):
    from validation.report.render_stored import cloth_runs_section

    figs, out = tmp_path / "figs", tmp_path / "out"
    figs.mkdir(), out.mkdir()
    rec = {"device": "GPU X", "date": "2026-12-17T03:00:00", "scene": "curtain", "n": 24000, "steps": 300,
           "step_ms_median": 0.83, "max_strain": 0.093, "stretch_limit": 0.1, "frozen_after_step_10": 0,
           "end_overlaps_total": 0, "pairs_max": 17, "uses_graph": True}
    (figs / "curtain_24000_GPU_X.json").write_text(json.dumps(dict(rec, sweep="tiled")))
    (figs / "curtain_24000_GPU_X_colours.json").write_text(json.dumps(dict(rec, sweep="colours", step_ms_median=1.5)))
    (figs / "curtain_24000_GPU_Y.json").write_text(json.dumps(dict(rec, device="GPU Y")))  # from before "sweep"
    (figs / "curtain_24000_GPU_X_final.png").write_bytes(b"png")
    (figs / "curtain_24000_GPU_X.gif").write_bytes(b"gif")
    (figs / "fast_particle_GPU_X.json").write_text(json.dumps({"device": "GPU X", "n": 24000}))  # not a cloth run
    (figs / "curtain_96_simulator.json").write_text(json.dumps(dict(rec, simulator=True, n=96)))  # CPU times
    text = "\n".join(cloth_runs_section(out, figs))
    rows = [line for line in text.splitlines() if line.startswith("| curtain")]
    assert ("| curtain | 24000 | - | tiled | GPU X | 2026-12-17 | 300 | 0.83 | <= 1 | yes | 0.093 | 0.1 | 0 | 0 | 17 |"
            in rows)
    assert "| 24000 | - | a launch a colour | GPU X | 2026-12-17 | 300 | 1.5 | <= 1 |" in "\n".join(rows)
    assert "| 24000 | - | before the tiled sweep | GPU Y |" in "\n".join(rows)
    assert len(rows) == 3
    assert "(curtain_24000_GPU_X_final.png)" in text and "(curtain_24000_GPU_X.gif)" in text
    assert (out / "curtain_24000_GPU_X.gif").exists() and (out / "curtain_24000_GPU_X_final.png").exists()
    assert "No cloth run" in "\n".join(cloth_runs_section(out, tmp_path / "out"))
    assert "held in all 3 runs." in text  # the guarantees' sentence, as the sweep has it
    (figs / "curtain_1000000_GPU_X.json").write_text(json.dumps(dict(rec, n=10**6, max_strain=0.16)))
    (figs / "curtain_24000_GPU_Z.json").write_text(json.dumps({k: v for k, v in rec.items() if k != "stretch_limit"}))
    text = "\n".join(cloth_runs_section(out, figs))
    # stored runs keep the code of their day: a broken one is said plainly, never in bold as today's failure
    assert ("broke in 1 of the 5 runs checked (older code, not this run's): curtain of 1000000 particles on GPU X "
            "(2026-12-17, before the tiled sweep) (strain 0.16 over its limit 0.1)." in text)
    assert "**" not in [line for line in text.splitlines() if "broke in" in line][0]
    assert "One stored run predates the count" not in text  # GPU Z lacks only its limit: checked against 0.1
    # the tiled and the colour-launched curtain of one day, compared over the steps both ran
    steps = dict(rec, steps=8, step_ms=[9.0] * 5 + [1.0, 1.2, 0.8])
    (figs / "curtain_24000_GPU_X.json").write_text(json.dumps(dict(steps, sweep="tiled")))
    (figs / "curtain_24000_GPU_X_colours.json").write_text(json.dumps(
        dict(steps, sweep="colours", steps=7, step_ms=[9.0] * 5 + [3.0, 3.6])))
    text = "\n".join(cloth_runs_section(out, figs))
    assert ("The curtain of 24000 particles on GPU X (2026-12-17), steps 6 to 7 of both runs: 1.1 ms a step tiled, "
            "3.3 ms with a launch a colour (3.00x)." in text)
    assert text.count("ms with a launch a colour") == 1  # no pair of another device or day
    # a run of the float64 twin (``--engine twin``): its own paragraph and pictures, never a row of step times
    twin = {"engine": "float64-twin", "device": "CPU (float64 numpy twin)", "date": "2026-12-18T01:00:00",
            "scene": "curtain", "n": 24000, "steps": 300, "radius_over_L": 0.4, "max_strain": 0.0796,
            "stretch_limit": 0.1, "frozen_after_step_10": 0, "end_overlaps_total": 0, "pairs_max": 16,
            "twin_cpu_ms_median": 900.0}
    (figs / "curtain_24000_float64-twin.json").write_text(json.dumps(twin))
    (figs / "curtain_24000_float64-twin_final.png").write_bytes(b"png")
    text = "\n".join(cloth_runs_section(out, figs))
    device_part = text.split("float64 twin on a CPU")[0]
    assert len([line for line in device_part.splitlines() if line.startswith("| curtain")]) == 5
    assert "in its float64 twin on a CPU" in text and "(curtain_24000_float64-twin_final.png)" in text
    assert "| curtain | 24000 | 0.4 L | 2026-12-18 | 300 | 0.0796 | 0.1 | 0 | 0 | - | 16 |" in text
    assert "held in the one run." in text.split("float64 twin on a CPU")[1]
    (figs / "curtain_24000_float64-twin.json").write_text(json.dumps(dict(twin, end_overlaps_total=2)))
    broke = "\n".join(cloth_runs_section(out, figs)).split("float64 twin on a CPU")[1]
    assert ("broke in the one run checked (older code, not this run's): curtain of 24000 particles (300 steps, R = 0.4 "
            "L, 2026-12-18) (2 end" in broke)
    empty = tmp_path / "only_twin"
    empty.mkdir()
    (empty / "curtain_24000_float64-twin.json").write_text(json.dumps(twin))
    text = "\n".join(cloth_runs_section(out, empty))
    assert "No cloth run is stored" in text and "float64 twin on a CPU" in text


def test_the_local_radius_a_real_collision_needs_is_the_one_the_table_measures():
    """Section 6 on the shipped funnel frames: at every factor of the local scheme, the collisions whose needed
    R/L (``needed_R_over_local_L``) is at most that factor are the ones the table counts as caught, so the
    closing sentence's 'half the collisions need R/L above ...' speaks of the table's own scheme.  (A measure over
    the longest incident edge, as before, said 0.500 'within R <= L/2' beside a table that caught 45% there.)"""
    from validation.ground_truth import FUNNEL_DIR
    from validation.report.render import real_frames_summary
    from validation.report.tasks import real_frames_task

    if not FUNNEL_DIR.exists():
        pytest.skip(f"{FUNNEL_DIR} not found")
    r = real_frames_task(crop=0.006, factors=(0.3, 0.5))
    need = np.array(r["needed_R_over_local_L"])
    true_total = r["records"][0]["vf_true"] + r["records"][0]["ee_true"]
    assert len(need) + r["collisions_joining_only_mesh_neighbours"] == true_total
    for rec in (x for x in r["records"] if x["scheme"] == "local"):
        assert int((need <= rec["R_over_L"]).sum()) == rec["vf_caught"] + rec["ee_caught"], rec
    text = real_frames_summary(r)
    assert f"the hardest {need.max():.3f}" in text
    assert (", beyond the paper's R <= L/2" in text) == (need.max() > 0.5)



def test_the_gpu_configurations_are_planned_to_fit_their_runs():
    """gpu under 8 minutes with 12 workers (issue 31), gpu-extended under one 10-minute device call; and the sweep
    scene at the paper's scale, its truth every k-th step with k said."""
    from validation.report import config as rc

    total = lambda cfg: rc.plan(cfg, 12, timing_alone=True)[-1][1]  # noqa: E731
    assert total(rc.GPU) < 480 and total(rc.GPU_EXTENDED) < 600
    big = [r for r in rc.GPU.sweep_scenes if r.n >= 24000]
    assert big and big[0].scene == "gathered-curtain" and big[0].truth_every > 1
    assert max(rc.GPU_EXTENDED.timing_sizes) >= 1_000_000 and min(rc.GPU_EXTENDED.quadtree.sizes) >= 96000


def test_merge_joins_two_runs_and_renders_every_section(tmp_path):
    """--merge: one report of a gpu run and a gpu-extended run (recorded simulator runs and stored GPU records stand
    for them): each section from the run that has it, the two runs' Fig. 12 records in one sweep, verdicts anew;
    and report.md renders GPU-shaped sections (the step timing, the quadtree) without a GPU."""
    import copy

    from validation.report import config as rc
    from validation.report.cli import merge_reports, write_report

    fix = ROOT / "tests" / "fixtures"
    full = json.loads((fix / "report_simulator_2026-12-23.json").read_text())
    part_a = {k: v for k, v in copy.deepcopy(full).items() if k not in ("quadtree", "time_step")}
    fig12 = json.loads((fix / "fig12_NVIDIA_H200_2026-12-13.json").read_text())
    part_a["timing"] = [dict(copy.deepcopy(fig12), source="this run",
                             records=[r for r in fig12["records"] if r["n"] <= 24000])]
    part_b = {"run": dict(full["run"], config="gpu-extended", seconds=100.0),
              "quadtree": json.loads((fix / "quadtree_NVIDIA_H200_2026-12-24.json").read_text()),
              "time_step": full["time_step"],
              "timing": [dict(copy.deepcopy(fig12), source="this run",
                              records=[r for r in fig12["records"] if r["n"] > 24000])]}
    merged = merge_reports([part_a, part_b])
    assert merged["quadtree"] and merged["radius_sweep"] and merged["time_step"]
    this = [d for d in merged["timing"] if d["source"] == "this run"]
    assert len(this) == 1 and len(this[0]["records"]) == len(fig12["records"])
    said = {v["id"]: v["verdict"] for v in merged["verdicts"]}
    assert said["quadtree_depth"] == "holds in part" and said["linear_time"] == "holds in part"  # as recorded
    assert merged["run"]["config"].endswith("+ gpu-extended") and len(merged["run"]["merged"]) == 2
    merged["step_timing"] = {"device": "GPU X", "simulator": False, "source": "stored", "scene": "gathered-curtain",
                             "n": 24000, "R_over_L": 0.35, "steps": 480, "step_ms_median": 1.2,
                             "detect_ms_per_step": 0.3, "triangles_ms_per_step": 20.0, "pairs_last_step": 900,
                             "method": "spatial-hash", "uses_graph": True}
    write_report(merged, rc.GPU, tmp_path)
    md = (tmp_path / "report.md").read_text()
    for part in ("## 7.", "## 8.", "## 9.", "## 10.", "| 95922 | 4 |", "gpu-extended", "Regimes of"):
        assert part in md, part


def test_an_extended_only_run_writes_its_report(tmp_path):
    """The gpu-extended configuration's shape (Fig. 12 with the all-pairs passes capped, the quadtree, the time step;
    no FCL, truth or sweep) run end to end at simulator sizes in this process: every section renders, the ones it
    does not run say so, and the all-pairs methods stop at their cap."""
    import time as _time
    from dataclasses import replace

    from validation.report import config as rc
    from validation.report.cli import assemble, measure, run_record, parse_args, write_report

    cfg = replace(rc.GPU_EXTENDED, name="extended-at-simulator-sizes", costs=rc.COSTS["simulator"],
                  timing_sizes=(24, 40), timing_repeats=1, triangles_up_to=40, all_pairs_up_to=24,
                  quadtree=rc.QuadtreeStudy((120,), 0.2, (2, 4), 1, 10**9),
                  time_step=rc.TimeStepStudy(rc.SceneRun("drape-staggered", "drape", dict(nx=3, ny=6, stagger=True)),
                                             (1 / 200, 1 / 100), 0.4, 0.02))
    run = run_record(cfg, parse_args(["--out", str(tmp_path)]), 1, [])
    rep = assemble(run, measure(cfg, 2011, 1, run, tmp_path), _time.time(), tmp_path)
    write_report(rep, cfg, tmp_path)
    this = next(d for d in rep["timing"] if d["source"] == "this run")
    assert {r["n"] for r in this["records"] if r["method"] == "balanced"} == {24}
    assert {r["n"] for r in this["records"] if r["method"] == "spatial-hash"} == {24, 40}
    assert len(rep["quadtree"]["records"]) == 2 and len(rep["time_step"]) == 2
    assert rep["time_step"][0]["dev_p95_over_L"] == 0.0  # the smallest dt is its own reference
    md = (tmp_path / "report.md").read_text()
    assert md.count("Not run in this configuration") >= 4 and "## 8." in md and "## 9." in md
    said = {v["id"]: v["verdict"] for v in rep["verdicts"]}
    assert said["fcl_agreement"] == "not measured" and len(said) >= 20
