"""Run a cloth scene with detection and response on: time per step, the step's guarantees, an animation.

    python -m validation.sim.run [--scene curtain] [--nx 160 --ny 150] [--steps 300] [--frames 30]
                                     [--dt 0.0025] [--sweep colours] [--mesh-every 0] [--engine device]
                                     [--out out/curtain]

Every step runs on the device as one captured sequence (``validation.sim.cloth``); the host reads the step's
statistics from mapped memory and copies positions back only for the frames it draws.  ``--engine twin``
steps the same cloth with its float64 twin on the CPU instead (``validation.sim.twin.TwinCloth``):
the same step within each particle's rounding, so the same strain, freezes, overlaps and pictures, on a
machine without a GPU (a step of the 24K curtain takes under a second of numpy, where the simulator would
take minutes); its record says ``"engine": "float64-twin"``, its file is ``<scene>_<n>_float64-twin.json`` and
its times are CPU times of numpy, no step times.  Writes into ``--out`` (an ignored folder by default):

* ``<scene>_<n>_<device>_<sweep>.json`` for the device engine (``..._colours.json``, the strain sweeps launched
  a colour at a time, or ``..._tiled.json`` with ``--sweep tiled``, one launch a sweep, the version kept beside
  it; records from before the tiled sweep have no suffix): device, date, sizes, every step's time and the
  median over the steps after the first five (compilation and capture), and the guarantees over the whole
  run: the largest structural strain, fail-safe freezes after step 10, end-of-step overlaps, plus pairs per
  step.  A run ended by SIGTERM (a device call's time limit) or Ctrl-C records the steps it took
  (``"steps"``, beside ``"steps_asked"`` and ``"cut_off"``), writes its pictures and exits with 124;
* ``<scene>_<n>_<device>_<sweep>_steps.png``: per step, the strain, the colliding pairs and the frozen particles;
* ``<scene>_<n>_<device>_<sweep>.gif``: the animation (``--frames`` frames, drawn from a grid subsampled to
  about 80 x 80 so that a million particles still draw), and ``..._final.png``, its last frame;
* with ``--mesh-every K``: a PLY mesh of the full cloth every K steps (meshio; any viewer opens them).
"""

from __future__ import annotations

import argparse
import datetime
import json
import signal
from pathlib import Path

import numpy as np
from tqdm import tqdm

import kernels
from validation import cli
from validation.sim import twin as cloth_reference
from validation.sim import scenes
from validation.sim.model import SWEEPS
from validation.frames import export_mesh


CUT_OFF_STATUS = 124  # what timeout(1) returns for a command it ended: a run cut short says so


class CutOff(Exception):
    """SIGTERM arrived (a time limit): stop stepping, record the steps taken."""


def _raise_cut_off(signum, _frame):
    raise CutOff(signal.Signals(signum).name)


ENGINES = ("device", "twin")
TWIN = cloth_reference.TWIN_ENGINE


SIMULATOR_MAX_N = 2000  # more particles than the simulator steps in reasonable time (it runs a thread at a time)


def guarantees_line(rec: dict) -> str:
    """The run's verdict in one line: the three guarantees, and whether contact put them to the test."""
    broke = ([f"strain {100 * rec['max_strain']:.2f}% over the {100 * rec['stretch_limit']:g}% limit"]
             if rec["max_strain"] > rec["stretch_limit"] else [])
    broke += [f"{rec['frozen_after_step_10']} particle-steps frozen after step 10"] if rec["frozen_after_step_10"] else []
    broke += [f"{rec['end_overlaps_total']} end-of-step overlaps"] if rec["end_overlaps_total"] else []
    line = (f"guarantees BROKEN: {'; '.join(broke)}" if broke else
            f"guarantees held: largest strain {100 * rec['max_strain']:.2f}% (limit {100 * rec['stretch_limit']:g}%), "
            "no freeze after step 10, no end-of-step overlap")
    if rec["steps_with_contact"]:
        return line + f"; contact in {rec['steps_with_contact']} of {rec['steps']} steps (up to {rec['pairs_max']} pairs)"
    return line + (f"; but no contact in its {rec['steps']} steps, so the contact rounds were not tested (a curtain's "
                   "folds meet only once its rail has gathered them: run more steps)")


def subsampled(cloth, target: int = 80):
    """(row-major particle ids, faces) of the cloth's grid subsampled to about target x target."""
    sx, sy = max(1, cloth.nx // target), max(1, cloth.ny // target)
    ix, iy = np.arange(0, cloth.nx, sx), np.arange(0, cloth.ny, sy)
    ids = (iy[:, None] * cloth.nx + ix[None, :]).ravel()
    from validation.grids import flat_grid, triangulate_grid

    return ids, triangulate_grid(flat_grid(len(ix), len(iy)), len(ix), len(iy))


def frame_limits(frames) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lower corner, upper corner, box) of axes that hold every one of ``frames`` ((step, positions) pairs), fixed
    for the whole animation: a thin side (a curtain's depth) gets a fifth of the largest, so that its ticks do not
    collide, and every frame is drawn in the same box (the curtain's x no longer shrinks from +-0.4 to +-0.3
    while its rail closes)."""
    every = np.concatenate([np.asarray(x) for _, x in frames])
    lo, hi = every.min(axis=0), every.max(axis=0)
    box = np.maximum(hi - lo, 0.2 * (hi - lo).max()) + 1e-9
    mid = (lo + hi) / 2
    return mid - box / 2, mid + box / 2, box


def draw(ax, x, faces, title, limits=None):
    """One frame on ``ax``, inside ``limits`` (``frame_limits``; by default this frame's own)."""
    from matplotlib.ticker import FixedLocator, MaxNLocator

    ax.clear()
    ax.plot_trisurf(x[:, 0], x[:, 1], x[:, 2], triangles=faces, cmap="viridis", linewidth=0.05, edgecolor="k")
    lo, hi, box = frame_limits([(0, x)]) if limits is None else limits
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(box))  # (it scales an array it is given in place)
    for axis, a, b, side in zip((ax.xaxis, ax.yaxis, ax.zaxis), lo, hi, box):
        # a side under half the largest gets two ticks, near its ends: three labels on a short axis run into each other
        thin = side < 0.5 * box.max()
        axis.set_major_locator(FixedLocator(np.round([a + 0.2 * side, b - 0.2 * side], 2)) if thin else MaxNLocator(4))
    ax.tick_params(axis="z", pad=6)
    ax.set_xlabel("x (m)", labelpad=6)
    ax.set_ylabel("y (m)", labelpad=6)
    ax.set_zlabel("z (m)", labelpad=14)  # clear of the z ticks' labels (-0.8 collided with it)
    ax.set_title(title, fontsize=9)


def plot_steps(history, path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [h["step"] for h in history]
    fig, axes = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
    axes[0].plot(steps, [100 * h["max_strain"] for h in history], label="largest structural strain")
    axes[0].axhline(10, color="gray", ls=":", label="the limit (10%)")
    axes[0].set_ylabel("strain (%)")
    axes[1].plot(steps, [h["pairs"] for h in history], color="C1", label="candidates of the exact check")
    axes[1].set_ylabel("pairs")
    axes[2].plot(steps, [h["frozen"] for h in history], color="C3", label="frozen by the fail-safe")
    axes[2].plot(steps, [h["end_overlaps"] for h in history], color="C2", ls="--", label="end-of-step overlaps")
    axes[2].set_ylabel("particles / pairs")
    axes[2].set_ylim(bottom=0, top=max(1, *(max(h["frozen"], h["end_overlaps"]) for h in history)) * 1.1)
    axes[2].set_xlabel("step")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m validation.sim.run", description=__doc__.splitlines()[0])
    ap.add_argument("--scene", choices=sorted(scenes.SCENES), default="curtain")
    ap.add_argument("--nx", type=cli.grid_side, default=None, help="grid width (default: the scene's; 160 for the curtain)")
    ap.add_argument("--ny", type=cli.grid_side, default=None, help="grid height (default: the scene's)")
    ap.add_argument("--steps", type=cli.positive_int, default=300, help="time steps (default 300)")
    ap.add_argument("--radius-over-L", type=cli.radius_over_L, default=0.4, help="R / L, in (0, 0.5] (default 0.4)")
    ap.add_argument("--dt", type=cli.positive_float, default=None, help="time step in s (default: the scene's, 1/400)")
    ap.add_argument("--method", choices=kernels.GRAPH_METHODS, default=None,
                    help="detection method (default spatial-hash; the device engine's only)")
    ap.add_argument("--sweep", choices=SWEEPS, default=None,
                    help="strain sweeps: a launch a colour (default), or one tiled launch a sweep (the device "
                         "engine's only)")
    ap.add_argument("--frames", type=cli.nonnegative_int, default=30, help="animation frames (0: no animation)")
    ap.add_argument("--mesh-every", type=cli.nonnegative_int, default=0, help="write a PLY mesh every K steps (0: none)")
    ap.add_argument("--engine", choices=ENGINES, default=ENGINES[0],
                    help="device: the step on the GPU (or the simulator); twin: its float64 twin on the CPU")
    ap.add_argument("--out", type=Path, default=Path("out") / "curtain", help="output folder (default out/curtain)")
    args = ap.parse_args(argv)
    twin = args.engine == "twin"
    if twin and (args.method or args.sweep):
        ap.error("--method and --sweep choose the device's kernels; the twin (--engine twin) has neither: it finds "
                 "the candidates with kernels.reference and sweeps the colours in numpy")
    args.method, args.sweep = args.method or "spatial-hash", args.sweep or SWEEPS[0]
    print("the float64 twin on the CPU (numpy)" if twin else kernels.backend_description())
    size = {k: v for k, v in (("nx", args.nx), ("ny", args.ny), ("dt", args.dt)) if v is not None}
    device_cloth = scenes.SCENES[args.scene](radius_over_L=args.radius_over_L, method=args.method, sweep=args.sweep,
                                             **size)
    if kernels.IS_SIMULATOR and not twin and device_cloth.n > SIMULATOR_MAX_N:
        ap.error(f"{device_cloth.n} particles in the CUDA simulator would take minutes a step (no GPU here): pass "
                 f"--engine twin for the same step in float64 numpy, or --nx/--ny for at most {SIMULATOR_MAX_N} "
                 "particles")
    cli.check_output_folder(ap, args.out)  # (after the refusals above: a refused run writes nothing)
    cloth = cloth_reference.TwinCloth(device_cloth) if twin else device_cloth
    stem = (f"{args.scene}_{cloth.n}_{TWIN}" if twin else
            f"{args.scene}_{cloth.n}_{cli.device_slug(kernels.device_name())}_{cloth.sweep}")
    frames_at = set(np.linspace(0, args.steps - 1, args.frames).round().astype(int).tolist()) if args.frames else set()
    ids, faces = subsampled(cloth)
    frames = []
    cut_off = None
    # a device call's time limit ends a long run with SIGTERM: the steps taken so far are still recorded
    previous = signal.signal(signal.SIGTERM, _raise_cut_off)
    try:
        for k in tqdm(range(args.steps), desc=f"{args.scene} n={cloth.n}", mininterval=2.0):
            cloth.step(read_back=False)
            if k in frames_at:
                frames.append((cloth.step_index, cloth.x[ids].copy()))
            if args.mesh_every and (k + 1) % args.mesh_every == 0:
                export_mesh(args.out / f"{stem}_step{cloth.step_index:04d}.ply", cloth.x, cloth.faces)
    except (CutOff, KeyboardInterrupt) as exc:
        cut_off = str(exc) or type(exc).__name__
    finally:
        signal.signal(signal.SIGTERM, previous)
    hist = cloth.history
    if not hist:
        print(f"cut off ({cut_off}) before the first step ended: nothing to record")
        raise SystemExit(CUT_OFF_STATUS)
    timed = hist[min(5, len(hist) - 1):]  # the first steps include compilation and the capture
    out = {"engine": TWIN if twin else "device",
           "device": "CPU (float64 numpy twin)" if twin else kernels.device_name(),
           "date": datetime.datetime.now().isoformat(timespec="seconds"),
           "simulator": kernels.IS_SIMULATOR and not twin, "scene": args.scene, "nx": cloth.nx, "ny": cloth.ny,
           "n": cloth.n, "steps": len(hist), "steps_asked": args.steps, "cut_off": cut_off,
           "dt": cloth.dt, "radius_over_L": args.radius_over_L,
           **cloth.guarantees(), "frozen_total": int(sum(h["frozen"] for h in hist)),
           "pairs_median": float(np.median([h["pairs"] for h in hist])),
           "pairs_max": int(max(h["pairs"] for h in hist)),
           "steps_with_contact": int(sum(h["pairs"] > 0 for h in hist)),
           "response_rounds": cloth.response_rounds,
           "limit_iterations": cloth.limit_iterations}
    if twin:  # CPU times of numpy: kept apart from step times (the report's tables of device runs skip them)
        out.update({"method": "kernels.reference (float64)",
                    "twin_cpu_ms_median": float(np.median([h["step_ms"] for h in hist]))})
    else:
        out.update({"method": args.method, "sweep": cloth.sweep, "uses_graph": cloth.captured.uses_graph,
                    "why_eager": cloth.captured.why_eager,
                    "step_ms_median": float(np.median([h["step_ms"] for h in timed])),
                    "step_ms_p90": float(np.percentile([h["step_ms"] for h in timed], 90)),
                    "capacity": cloth.capacity,
                    # every step's time, so that runs of different lengths compare over the same steps
                    "step_ms": [round(h["step_ms"], 4) for h in hist]})
    (args.out / f"{stem}.json").write_text(json.dumps(out, indent=1))  # first: the pictures take seconds
    if cut_off:
        print(f"cut off ({cut_off}) after {len(hist)} of {args.steps} steps: recorded what ran")
    where = ("float64 twin on the CPU" if twin else
             "CUDA simulator, CPU times" if kernels.IS_SIMULATOR else kernels.device_name())
    plot_steps(hist, args.out / f"{stem}_steps.png", f"{args.scene}, {cloth.n} particles, R = {args.radius_over_L} L "
               f"({where}): a step's guarantees")
    if frames:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.animation import FuncAnimation, PillowWriter

        fig = plt.figure(figsize=(5.5, 4.6))
        ax = fig.add_subplot(projection="3d")
        label = lambda s: f"{args.scene}, {cloth.n} particles, step {s} ({where})"  # noqa: E731
        limits = frame_limits(frames)  # one box for every frame
        anim = FuncAnimation(fig, lambda f: draw(ax, frames[f][1], faces, label(frames[f][0]), limits),
                             frames=len(frames))
        anim.save(args.out / f"{stem}.gif", writer=PillowWriter(fps=6))
        draw(ax, frames[-1][1], faces, label(frames[-1][0]), limits)
        fig.savefig(args.out / f"{stem}_final.png", dpi=110, bbox_inches="tight")
        plt.close(fig)
    print(json.dumps({k: v for k, v in out.items() if k != "step_ms"}, indent=1))
    print(guarantees_line(out))
    print(f"wrote {args.out / stem}.json and its pictures")
    if cut_off:
        raise SystemExit(CUT_OFF_STATUS)


if __name__ == "__main__":
    main()
