"""Each claim of Ji & Liu (2011) against what a report run measured: small pure rules, one per claim.

Every rule takes the numbers a section of ``validation.report`` computed and returns a
:class:`Verdict`: the claim, what was measured (a sentence with the numbers), the verdict
(``holds``, ``holds in part``, ``does not hold``, or ``not measured`` when the run had no data
for it) and the section it comes from.  The rules are written so that each can come out
either way; the thresholds they use are named constants below, with the reason for each.
``compute_verdicts``, at the end, applies every rule to one report's numbers: the table report.md opens with.
No numba here: the rules are tested without the simulator.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from validation.report.markdown import S_FCL, S_SQRT2, S_SWEEP, S_TIMING, S_TRUTH
from validation.runs import frame_ms, loglog_slope

HOLDS, PARTLY, FAILS, UNMEASURED = "holds", "holds in part", "does not hold", "not measured"
VERDICTS = (HOLDS, PARTLY, FAILS, UNMEASURED)

CLAIMED = math.sqrt(2) / 4  # the paper's threshold R/L (Fig. 9)
THRESHOLD_TOL = 1e-3  # a bisection on R/L is "the same threshold" within this
FCL_TOI_TOL = 2e-4  # FCL stops conservative advancement at 1e-4 (fixed inside FCL): twice that, for float32
LINEAR_SLOPE = 1.2  # a log-log slope up to this is "linear" (fixed costs bend small sizes below 1)
QUADRATIC_SLOPE = 1.6  # from here on the n^2 of all-pairs work shows: not linear
FASTER = 1.1  # one method "is faster" when the other takes at least 10% longer (medians; below is noise)
BALANCED_SPREAD = 1  # the balanced pass gives every thread the same tests, one more for half of them if n is even
A_LITTLE = 0.5  # "a little penetration": fewer than half the particles that could fall through did
GROWS = 1.1  # distortion "grows" into a band when its median is at least 10% above the band below


@dataclass(frozen=True)
class Verdict:
    claim: str
    measured: str
    verdict: str
    section: str  # the heading of the section the numbers come from

    def __post_init__(self):
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict must be one of {VERDICTS}, got {self.verdict!r}")

    def as_record(self) -> dict:
        return asdict(self)

    def sentence(self) -> str:
        """The closing sentence of a section: the measurement, then the verdict."""
        return f"**Result: {self.verdict}.** {self.claim}: {self.measured}."


def _fmt(x: float) -> str:
    return f"{x:.3g}"


def _runs(records) -> str:
    """'drape at R/L 0.25, 0.3; twist at 0.3' for a list of records."""
    by_scene: dict[str, list] = {}
    for r in records:
        by_scene.setdefault(r["scene"], []).append(_fmt(r["R_over_L"]))
    return "; ".join(f"{scene} at R/L {', '.join(rs)}" for scene, rs in by_scene.items())


# ------------------------------------------------------------------ 1. FCL ---------------------------------

def fcl_agreement(fcl: dict, section: str) -> Verdict:
    claim = "The swept-sphere test and its time of impact agree with FCL's continuous collision"
    if not fcl.get("compared"):
        return Verdict(claim, "no pair was compared", UNMEASURED, section)
    explained = fcl["misses"] + fcl["extras"] - fcl["unexplained"]
    measured = (f"{fcl['agree']} of {fcl['compared']} pairs agree, {explained} differences explained by FCL's "
                f"documented limits, {fcl['unexplained']} unexplained; largest toi difference "
                f"{fcl['max_toi_diff']:.2g} (FCL's own tolerance 1e-4)")
    if fcl["unexplained"]:
        return Verdict(claim, measured, FAILS, section)
    if fcl["max_toi_diff"] > FCL_TOI_TOL:
        return Verdict(claim, measured + f", above {FCL_TOI_TOL:g}", PARTLY, section)
    return Verdict(claim, measured, HOLDS, section)


# ------------------------------------------------------------------ 2. sqrt(2)/4 ----------------------------

def fig9_threshold(sqrt2: dict, section: str) -> Verdict:
    claim = (f"R >= sqrt(2)/4 L = {CLAIMED:.4f} L makes the spheres meet even in orthogonal edge-edge and "
             "vertex-face collisions (Fig. 9)")
    ee, vf = sqrt2["edge_edge"], sqrt2["vertex_face"]
    measured = f"the smallest catching R/L is {ee:.4f} edge-edge and {vf:.4f} vertex-face"
    worst = max(ee, vf)
    if worst > CLAIMED + THRESHOLD_TOL:
        measured, verdict = measured + f": R = {CLAIMED:.4f} L misses", FAILS
    elif worst < CLAIMED - THRESHOLD_TOL:
        measured, verdict = measured + ": a smaller R suffices (the bound holds but is not tight)", HOLDS
    else:
        measured, verdict = measured + ": the bound holds and is tight", HOLDS
    if sqrt2.get("hypotenuse_edge_edge") is not None:
        measured += (f" (two crossing hypotenuses, which Fig. 9 does not draw, need {sqrt2['hypotenuse_edge_edge']:.4f}"
                     " when only their own particles count)")
    return Verdict(claim, measured, verdict, section)


def no_collision_missed(truth_records, section: str) -> Verdict:
    """'At R ~ 0.353 L every collision is detected, as the experiments confirm' (Sec. 3.1).

    Counted over the true triangle collisions between elements that no spring joins (the method excludes
    spring partners by design), at the smallest R/L >= sqrt(2)/4 of the run, per scene, two ways: caught by
    the colliding elements' own particles (Fig. 9's argument: ``far_caught_own``), and caught by their
    1-ring neighbourhoods (the patches the spheres stand for, where a response acts: ``far_caught_patch``).
    The claim is judged on the own particles: holds: they catch every one in every scene; holds in part: in
    some scenes; does not hold: every scene misses some.  The neighbourhoods' count is context, not credit:
    they catch every collision at R/L = 0.25 too, a radius the paper says penetrates, so they cannot tell the
    claimed radius from a smaller one.
    """
    claim = "At R = sqrt(2)/4 L every collision is detected (Sec. 3.1)"
    at = [r for r in truth_records if r["R_over_L"] >= CLAIMED - 1e-9]
    if not at:
        return Verdict(claim, "no run at R >= sqrt(2)/4", UNMEASURED, section)
    r_at = min(r["R_over_L"] for r in at)
    rows = [r for r in at if r["R_over_L"] == r_at and r["far_true"] > 0]
    if not rows:
        return Verdict(claim, "no scene had a collision between elements that no spring joins", UNMEASURED, section)
    own = [r for r in rows if r["far_caught_own"] == r["far_true"]]
    patch = [r for r in rows if r["far_caught_patch"] == r["far_true"]]
    measured = (f"at R/L = {r_at:.4f}, of the true collisions between elements no spring joins, the colliding "
                "elements' own particles caught " + ", ".join(f"{r['far_caught_own']} of {r['far_true']} ({r['scene']})"
                                                               for r in rows)
                + "; their 1-ring neighbourhoods caught " + ", ".join(f"{r['far_caught_patch']} ({r['scene']})"
                                                                      for r in rows))
    if len(own) == len(rows):
        return Verdict(claim, measured, HOLDS, section)
    if len(patch) == len(rows):
        measured += " (the neighbourhoods catch every one, as they do at smaller radii: no credit for the claim)"
    return Verdict(claim, measured, PARTLY if own else FAILS, section)


# ------------------------------------------------------------------ 4. Table 1 ------------------------------

@dataclass(frozen=True)
class Band:
    lo: float
    hi: float
    effect: str  # the paper's words
    penetration: bool  # does the paper's effect include penetration?

    @property
    def name(self) -> str:
        if self.lo == 0:
            return f"R < {self.hi:g} L"
        if math.isinf(self.hi):
            return f"R >= {self.lo:g} L"
        return f"{self.lo:g} L <= R < {self.hi:g} L"

    def holds(self, r_over_l: float) -> bool:
        return self.lo <= r_over_l + 1e-12 < self.hi


TABLE1 = (Band(0.0, 0.3, "a little penetration", True), Band(0.3, 0.4, "good", False),
          Band(0.4, 0.5, "local distortion", False), Band(0.5, math.inf, "severe distortion", False))


def paper_band(r_over_l: float) -> Band:
    return next(b for b in TABLE1 if b.holds(r_over_l))


def penetrated(rec: dict) -> bool:
    return rec["penetrations"] > 0 or rec.get("fell_through", 0) > 0


def had_contact(rec: dict) -> bool:
    """A run whose cloth never touched itself says nothing about a radius."""
    return penetrated(rec) or rec.get("detected_pairs", 0) > 0


def leak_fraction(rec: dict) -> float | None:
    """Of the drape's falling particles over the table, the fraction that ended below it."""
    if rec.get("over_table"):
        return rec["fell_through"] / rec["over_table"]
    return None


def _band_rows(records, band: Band):
    return [r for r in records if band.holds(r["R_over_L"]) and had_contact(r)]


def _median_gap(rows) -> tuple[float, float] | None:
    """(median resting gap / L, median 2R / L) over the runs free of penetration: a layer that fell through
    has a negative 'gap', which is penetration, not distortion."""
    rows = [r for r in rows if r.get("layer_gap_over_L") is not None and not penetrated(r)]
    if not rows:
        return None
    return float(np.median([r["layer_gap_over_L"] for r in rows])), float(np.median([2 * r["R_over_L"] for r in rows]))


def table1_band(records, band: Band, section: str) -> Verdict:
    """One row of Table 1 against the sweep's runs in that band (runs with contact only).

    a little penetration: every run penetrates, and in none did half the falling layer go through;
    good: no run penetrates;
    local / severe distortion: no run penetrates and the distortion (the resting gap between the
    drape's layers, over L, in the runs free of penetration) is at least 10% above the band below.
    """
    claim = f"Table 1: {band.name} gives '{band.effect}'"
    rows = _band_rows(records, band)
    if not rows:
        return Verdict(claim, "no run with contact in this band", UNMEASURED, section)
    leaking = [r for r in rows if penetrated(r)]
    clean = [r for r in rows if not penetrated(r)]
    worst = max(rows, key=lambda r: r["penetrations"])
    if band.penetration:
        a_lot = [r for r in leaking if (leak_fraction(r) or 0.0) >= A_LITTLE]
        measured = f"{len(leaking)} of {len(rows)} runs penetrate (at most {worst['penetrations']} triangle " \
                   f"collisions, {worst['scene']} at R/L {_fmt(worst['R_over_L'])})"
        if a_lot:
            measured += "; not a little: " + ", ".join(
                f"{r['fell_through']} of {r['over_table']} falling particles went through ({r['scene']}, "
                f"R/L {_fmt(r['R_over_L'])})" for r in a_lot)
        if not leaking:
            return Verdict(claim, measured, FAILS, section)
        return Verdict(claim, measured, HOLDS if len(leaking) == len(rows) and not a_lot else PARTLY, section)
    measured = f"{len(clean)} of {len(rows)} runs free of penetration"
    if leaking:
        measured += f"; penetration in {_runs(leaking)} (up to {worst['penetrations']} triangle collisions)"
    if band.effect == "good":
        return Verdict(claim, measured, HOLDS if not leaking else (PARTLY if clean else FAILS), section)
    below = TABLE1[TABLE1.index(band) - 1]
    gap, gap_below = _median_gap(rows), _median_gap(_band_rows(records, below))
    if gap is None or gap_below is None:
        return Verdict(claim, measured + "; no distortion measured (no layered run free of penetration in this band and the one "
                       "below)", UNMEASURED if not leaking else FAILS, section)
    measured += (f"; resting gap between layers {gap[0]:.2f} L (median of the runs free of penetration; 2R = "
                 f"{gap[1]:.2f} L) against {gap_below[0]:.2f} L in {below.name}")
    grows = gap[0] >= GROWS * gap_below[0]
    if grows and not leaking:
        return Verdict(claim, measured, HOLDS, section)
    if not grows:
        return Verdict(claim, measured + ": no more distortion than below", FAILS, section)
    return Verdict(claim, measured, PARTLY, section)


def first_clean_radius(records, scene: str) -> float | None:
    """The smallest swept R/L from which every larger one of the scene is free of penetration."""
    rs = sorted((r for r in records if r["scene"] == scene), key=lambda r: r["R_over_L"])
    leaking = [r["R_over_L"] for r in rs if penetrated(r)]
    clean = [r["R_over_L"] for r in rs if not leaking or r["R_over_L"] > max(leaking)]
    return min(clean) if clean else None


# ------------------------------------------------------------------ 5. timing -------------------------------

def _series(records, method: str, value) -> tuple[np.ndarray, np.ndarray]:
    rs = sorted((r for r in records if r["method"] == method), key=lambda r: r["n"])
    return np.array([r["n"] for r in rs], float), np.array([value(r) for r in rs], float)


def linear_time(timing: dict | None, section: str, method: str = "balanced") -> Verdict:
    """Fig. 12: detection time per frame grows linearly with n.  ``timing``: one device's sweep (records with
    ``method``, ``n``, ``stage_ms``), or None when no GPU measured one."""
    claim = "Detection time per frame grows linearly with the number of particles (Fig. 12)"
    if not timing:
        return Verdict(claim, "no GPU timing (simulator times are not GPU times)", UNMEASURED, section)
    ns, ms = _series(timing["records"], method, frame_ms)
    if len(ns) < 3:
        return Verdict(claim, f"fewer than three sizes timed for `{method}`", UNMEASURED, section)
    slope = loglog_slope(ns, ms)
    top = loglog_slope(ns[-2:], ms[-2:])
    measured = (f"`{method}` on {timing['device']} ({timing['source']}): log-log slope {slope:.2f} over "
                f"n = {int(ns[0])}..{int(ns[-1])}, {top:.2f} between the two largest sizes")
    if slope > QUADRATIC_SLOPE or top > QUADRATIC_SLOPE:  # the top alone: fixed costs flatten the small sizes
        return Verdict(claim, measured, FAILS, section)
    if slope > LINEAR_SLOPE or top > LINEAR_SLOPE:
        return Verdict(claim, measured + " (the n^2 pair tests begin to show)", PARTLY, section)
    return Verdict(claim, measured, HOLDS, section)


def balanced_work(work: list[dict], timing: dict | None, section: str) -> Verdict:
    """Algorithm 1: every thread does the same (n-1)/2 tests, where the unbalanced split gives thread 0
    n-1 and the last none; on a GPU that should shorten the count pass.

    work: per size ``n`` (an even and an odd one), per method, the tests the count pass's threads did
    (``max``, ``min``, ``total``), measured by running the kernels on a cloud where every box overlaps
    every other; ``pairs`` = n(n-1)/2, the tests every method must do exactly once.
    """
    claim = "The balanced count pass gives every thread the same work and so runs faster than the unbalanced one"
    if not work:
        return Verdict(claim, "the work per thread was not measured", UNMEASURED, section)
    spread = max(w["balanced"]["max"] - w["balanced"]["min"] for w in work)
    ratio = min(w["unbalanced"]["max"] / max(w["balanced"]["max"], 1) for w in work)
    wrong_total = [w["n"] for w in work if w["balanced"]["total"] != w["pairs"] or w["unbalanced"]["total"] != w["pairs"]]
    measured = "; ".join(f"at n = {w['n']} the busiest thread does {w['unbalanced']['max']} tests unbalanced, "
                         f"{w['balanced']['max']} balanced (threads differ by {w['unbalanced']['max'] - w['unbalanced']['min']} "
                         f"and {w['balanced']['max'] - w['balanced']['min']})" for w in work)
    if wrong_total:
        return Verdict(claim, measured + f"; at n = {wrong_total} the passes do not test every pair exactly once",
                       FAILS, section)
    if spread > BALANCED_SPREAD or ratio < 1.5:
        return Verdict(claim, measured, FAILS, section)
    if not timing:
        return Verdict(claim, measured + "; no GPU timing of the count pass", PARTLY, section)
    n_b, count_b = _series(timing["records"], "balanced", lambda r: r["stage_ms"]["count"])
    n_u, count_u = _series(timing["records"], "unbalanced", lambda r: r["stage_ms"]["count"])
    common = sorted(set(n_b) & set(n_u))
    if not common:
        return Verdict(claim, measured + "; no GPU timing of both count passes", PARTLY, section)
    n = common[-1]
    t_b, t_u = count_b[list(n_b).index(n)], count_u[list(n_u).index(n)]
    measured += (f"; on {timing['device']} ({timing['source']}) the count pass takes {t_b:.3g} ms balanced, "
                 f"{t_u:.3g} ms unbalanced at n = {int(n)} ({t_u / t_b:.2f}x)")
    if t_u * FASTER < t_b:
        return Verdict(claim, measured + ": balanced, but the unbalanced pass is faster", FAILS, section)
    if t_u < FASTER * t_b:
        return Verdict(claim, measured + ": balanced, but not faster", PARTLY, section)
    return Verdict(claim, measured, HOLDS, section)


def particles_vs_triangles(workload: dict | None, timing: dict | None, section: str) -> Verdict:
    """The particle method against the naive triangle workload (15 CCD tests per candidate pair of triangles).

    workload: this run's ``n``, particle ``candidates`` and triangle ``triangle_candidates`` on one frame;
    timing: a GPU sweep with both ``balanced`` and ``triangles`` records.
    """
    claim = "Particles cost less than the triangle workload they replace (Sec. 3.2)"
    parts = []
    work_ratio = None
    if workload:
        work_ratio = 15 * workload["triangle_candidates"] / max(workload["candidates"], 1)
        parts.append(f"at n = {workload['n']}: {workload['candidates']} particle pairs with one sphere test each "
                     f"against {workload['triangle_candidates']} triangle pairs with 15 CCD tests each "
                     f"({work_ratio:.0f}x the narrow-phase tests)")
    time_ratio = None
    if timing:
        n_b, t_b = _series(timing["records"], "balanced", frame_ms)
        n_t, t_t = _series(timing["records"], "triangles", frame_ms)
        common = sorted(set(n_b) & set(n_t))
        if common:
            n = common[-1]
            tb, tt = t_b[list(n_b).index(n)], t_t[list(n_t).index(n)]
            time_ratio = tt / tb
            parts.append(f"on {timing['device']} ({timing['source']}) at n = {int(n)}: {tb:.3g} ms a frame against "
                         f"{tt:.3g} ms for the triangles' broad phase ({time_ratio:.2f}x)")
    if not parts:
        return Verdict(claim, "neither the workload nor GPU times were measured", UNMEASURED, section)
    measured = "; ".join(parts)
    if (work_ratio is not None and work_ratio <= 1) or (time_ratio is not None and time_ratio < 1 / FASTER):
        return Verdict(claim, measured, FAILS, section)
    if time_ratio is None:
        return Verdict(claim, measured + "; no GPU timing", PARTLY, section)
    if time_ratio < FASTER:
        return Verdict(claim, measured + ": fewer tests, but no faster", PARTLY, section)
    return Verdict(claim, measured, HOLDS, section)


# ------------------------------------------------------------------ the table ------------------------------

def latest_gpu_timing(timing: list[dict]) -> dict | None:
    gpu = [d for d in timing if not d["simulator"]]
    this_run = [d for d in gpu if d["source"] == "this run"]
    return (this_run or sorted(gpu, key=lambda d: d["date"]))[-1] if gpu else None


def workload(records) -> dict | None:
    """Candidates of the particles and of the triangles on the largest frame this run timed both on."""
    both = sorted({r["n"] for r in records if r["method"] == "balanced"}
                  & {r["n"] for r in records if r["method"] == "triangles"})
    if not both:
        return None
    n = both[-1]
    part = next(r for r in records if r["method"] == "balanced" and r["n"] == n)
    tri = next(r for r in records if r["method"] == "triangles" and r["n"] == n)
    return {"n": n, "candidates": part["candidates"], "triangle_candidates": tri["candidates"],
            "faces": tri["primitives"]}


def contact_rows(records, has_contact):
    """(rows to show, scenes left out because they never touched themselves)."""
    scenes = dict.fromkeys(r["scene"] for r in records)
    silent = [s for s in scenes if not any(has_contact(r) for r in records if r["scene"] == s)]
    return [r for r in records if r["scene"] not in silent], silent


def compute_verdicts(rep: dict) -> list[Verdict]:
    """The verdicts table: every rule above on one report's numbers, in the order of its sections."""
    gpu = latest_gpu_timing(rep["timing"])
    sweep, _ = contact_rows(rep["radius_sweep"], had_contact)
    truth, _ = contact_rows(rep["triangle_truth"], lambda r: r["vf_true"] + r["ee_true"] > 0)
    this_run = next((d for d in rep["timing"] if d["source"] == "this run"), None)
    return ([fcl_agreement(rep["fcl"], S_FCL), fig9_threshold(rep["sqrt2_over_4"], S_SQRT2),
             no_collision_missed(truth, S_TRUTH)]
            + [table1_band(sweep, band, S_SWEEP) for band in TABLE1]
            + [linear_time(gpu, S_TIMING), balanced_work(rep["work_per_thread"], gpu, S_TIMING),
               particles_vs_triangles(workload(this_run["records"]) if this_run else None, gpu, S_TIMING)])

