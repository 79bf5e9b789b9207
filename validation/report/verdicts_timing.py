"""The verdict rules on GPU time: Fig. 12 and its regimes, the balanced pass, particles against triangles and
CDCD (Section 5), the cloth step's detection share and rate (Section 7), and the quadtree (Section 8).

Simulator times are CPU times of simulated kernels: every rule here that judges a time says 'not measured' on
them, and judges a stored GPU run instead where one exists (the sentence names it).
"""

from __future__ import annotations

import numpy as np

from validation.report.verdict_core import FAILS, HOLDS, PARTLY, UNMEASURED, UNTESTED, Verdict
from validation.runs import frame_ms, loglog_slope

LINEAR_SLOPE = 1.2  # a log-log slope up to this is "linear" (fixed costs bend small sizes below 1)
QUADRATIC_SLOPE = 1.6  # from here on the n^2 of all-pairs work shows: not linear
# Fig. 12's verdict needs sizes where all-pairs work fills the GPU: on the H200 the balanced pass's slope was 0.93
# from 24K to 48K and 1.30 from 48K to 96K, so a sweep that stops below 96K cannot tell linear from n^2 (its
# "96K" sheet has 95,922 particles: the sheets round their sides)
LARGE_N = 90000
FASTER = 1.1  # one method "is faster" when the other takes at least 10% longer (medians; below is noise)
BALANCED_SPREAD = 1  # the balanced pass gives every thread the same tests, one more for half of them if n is even
SHARE_RANGE = (0.5, 0.9)  # Sec. 0: self-collision detection takes 50% to 90% of a simulation step
INTERACTIVE_MS = 1000 / 30  # a step at 30 a second, each shown: interactive
SLOW_MS = 100.0  # 10 a second: sluggish but still interactive in part
CULLS = 0.5  # "culls well": at least half of the particles never reach the pair tests
CHEAP = 0.1  # "its update is cheap": the refit is at most a tenth of the hierarchy's frame
NOT_CHEAP = 0.3
PAPER_SIZES = 24000  # the paper's curtain


def series(records, method: str, value=frame_ms) -> tuple[np.ndarray, np.ndarray]:
    rs = sorted((r for r in records if r["method"] == method), key=lambda r: r["n"])
    return np.array([r["n"] for r in rs], float), np.array([value(r) for r in rs], float)


def local_slopes(ns, ms) -> list[tuple[int, int, float]]:
    """(n, next n, log-log slope between them) over consecutive sizes."""
    return [(int(a), int(b), loglog_slope([a, b], [s, t])) for a, b, s, t in zip(ns, ns[1:], ms, ms[1:])]


def regimes(ns, ms) -> dict:
    """Where a method's time is linear and where n^2 takes over: ``linear_to``, the largest n up to which every
    local slope is at most LINEAR_SLOPE (None if the first one is not); ``quadratic_from``, the smallest n from
    which every local slope is at least QUADRATIC_SLOPE (None if the last one is not); the slopes."""
    slopes = local_slopes(ns, ms)
    linear_to = None
    for a, b, s in slopes:
        if s > LINEAR_SLOPE:
            break
        linear_to = b
    quadratic_from = None
    for a, b, s in reversed(slopes):
        if s < QUADRATIC_SLOPE:
            break
        quadratic_from = a
    return {"linear_to": linear_to, "quadratic_from": quadratic_from, "slopes": slopes,
            "linear_everywhere": bool(slopes) and all(s <= LINEAR_SLOPE for _, _, s in slopes)}


def linear_time(timing: dict | None, section: str, method: str = "balanced") -> Verdict:
    """Fig. 12: detection time per frame grows linearly with n.  Judged on the paper's method (``balanced``) over
    a GPU sweep reaching ``LARGE_N``: the n range over which it is linear (every local slope <= 1.2), where n^2
    takes over (every local slope from there >= 1.6), and which methods stay linear at every size.  holds:
    linear at every size; in part: linear over part of the range; does not hold: not even between the two
    smallest sizes."""
    claim = "Detection time per frame grows linearly with the number of particles (Fig. 12)"
    if not timing:
        return Verdict(claim, "no GPU timing (simulator times are not GPU times)", UNMEASURED, section)
    ns, ms = series(timing["records"], method)
    if len(ns) < 3:
        return Verdict(claim, f"fewer than three sizes timed for `{method}`", UNMEASURED, section)
    where = f"on {timing['device']} ({timing['source']})"
    if ns[-1] < LARGE_N:
        return Verdict(claim, f"`{method}` {where} timed up to n = {int(ns[-1])} only: below about 96K the all-pairs "
                       "passes still have idle lanes, so linear and n^2 look alike (the extended configuration runs "
                       "to 1M)", UNMEASURED, section)
    reg = regimes(ns, ms)
    slopes = ", ".join(f"{s:.2f} ({a // 1000}K-{b // 1000}K)" for a, b, s in reg["slopes"])
    measured = f"`{method}` {where}: local log-log slopes {slopes}"
    if reg["linear_to"] is not None:
        measured += f"; linear from n = {int(ns[0])} to {reg['linear_to']}"
    if reg["quadratic_from"] is not None:
        measured += f"; n^2 from n = {reg['quadratic_from']} on"
    else:
        measured += f"; no n^2 regime up to n = {int(ns[-1])}"
    steady = [m for m in sorted({r["method"] for r in timing["records"]})
              if m != method and series(timing["records"], m)[0].size >= 3
              and series(timing["records"], m)[0][-1] >= ns[-1]
              and regimes(*series(timing["records"], m))["linear_everywhere"]]
    measured += ("; linear at every size: " + ", ".join(f"`{m}`" for m in steady) if steady
                 else "; no method stays linear at every size")
    if reg["linear_everywhere"]:
        return Verdict(claim, measured, HOLDS, section)
    return Verdict(claim, measured, PARTLY if reg["linear_to"] is not None else FAILS, section)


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
    n_b, count_b = series(timing["records"], "balanced", lambda r: r["stage_ms"]["count"])
    n_u, count_u = series(timing["records"], "unbalanced", lambda r: r["stage_ms"]["count"])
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


def _at_largest_common(timing, a: str, b: str):
    n_a, t_a = series(timing["records"], a)
    n_b, t_b = series(timing["records"], b)
    common = sorted(set(n_a) & set(n_b))
    if not common:
        return None
    n = common[-1]
    return int(n), float(t_a[list(n_a).index(n)]), float(t_b[list(n_b).index(n)])


def particles_vs_triangles(workload: dict | None, timing: dict | None, section: str) -> Verdict:
    """The particle method against the naive triangle workload it replaces (Sec. 3.2), judged on GPU time per frame
    at the largest size both were timed on (the triangles' time is their broad phase alone, before any of the 15
    CCD tests a candidate needs: a lower bound of their cost).  holds: the triangles take at least 10% longer;
    does not hold: the particles do; in part: within 10%.  The narrow-phase tests of this run's frame are
    context: one sphere test a particle pair against 15 a triangle pair always favours the particles, so they
    cannot decide."""
    claim = "Particles cost less than the triangle workload they replace (Sec. 3.2)"
    parts = []
    if workload:
        parts.append(f"at n = {workload['n']}: {workload['candidates']} particle pairs with one sphere test each "
                     f"against {workload['triangle_candidates']} triangle pairs with 15 CCD tests each (context)")
    at = _at_largest_common(timing, "balanced", "triangles") if timing else None
    if at is None:
        return Verdict(claim, "; ".join(parts + ["no GPU timing of both"]), UNMEASURED, section)
    n, tb, tt = at
    parts.append(f"on {timing['device']} ({timing['source']}) at n = {n}: {tb:.3g} ms a frame against {tt:.3g} ms "
                 f"for the triangles' broad phase alone ({tt / tb:.2f}x)")
    measured = "; ".join(parts)
    if tt >= FASTER * tb:
        return Verdict(claim, measured, HOLDS, section)
    if tb >= FASTER * tt:
        return Verdict(claim, measured + ": the particles are slower", FAILS, section)
    return Verdict(claim, measured + ": no faster", PARTLY, section)


def cdcd(timing: dict | None, section: str) -> Verdict:
    """Fig. 12: 'slightly better than CDCD's O(kn)' (Govindaraju et al. 2005).  CDCD is not available here."""
    claim = "Slightly better than CDCD's O(kn) (Govindaraju et al. 2005, Fig. 12)"
    why = ("CDCD is not available here (no implementation of its chromatic decomposition and occlusion queries "
           "exists for this suite, and the paper's own CDCD times are not given as numbers), so the comparison "
           "cannot be repeated")
    at = _at_largest_common(timing, "balanced", "triangles") if timing else None
    if at:
        n, tb, tt = at
        why += (f"; instead, against the triangle workload CDCD also tests (Section 5): {tb:.3g} ms against "
                f"{tt:.3g} ms at n = {n} on {timing['device']}, and the peers of the stored benchmark (Section 5b)")
    return Verdict(claim, why, UNTESTED, section)


# ------------------------------------------------------------------ 7. the cloth step ----------------------

def _step_where(step: dict) -> str:
    return f"the {step.get('scene', 'curtain')} of {step['n']} particles on {step['device']} ({step['source']})"


def detection_share(step: dict | None, section: str) -> Verdict:
    """Sec. 0: self-collision detection takes 50-90% of a deformable simulation's time.  ``step``: a GPU run of
    the cloth step (``step_ms_median``) and its detection timed alone on the same frames (``detect_ms_per_step``:
    both detection rounds a step runs), with the triangle workload's frame beside it where timed
    (``triangles_ms_per_step``).  holds: our step's share lies in the range; in part: it does not, but a step
    detecting with the triangle workload would; does not hold: neither."""
    claim = "Self-collision detection takes 50% to 90% of a simulation step (Sec. 0)"
    if not step or step.get("simulator") or not step.get("detect_ms_per_step"):
        return Verdict(claim, "no GPU run of the cloth step (simulator times are not GPU times)", UNMEASURED, section)
    ms, det = step["step_ms_median"], step["detect_ms_per_step"]
    share = det / ms
    lo, hi = SHARE_RANGE
    measured = f"{_step_where(step)}: detection {det:.3g} ms of a {ms:.3g} ms step ({100 * share:.0f}%)"
    if lo <= share <= hi:
        return Verdict(claim, measured, HOLDS, section)
    tri = step.get("triangles_ms_per_step")
    if tri:
        tri_share = tri / (ms - det + tri)
        measured += (f"; detecting with the triangle workload instead ({tri:.3g} ms) it would be "
                     f"{100 * tri_share:.0f}%")
        if lo <= tri_share <= hi:
            return Verdict(claim, measured + ": the share the paper describes is the triangles', which the particle "
                           "method shrinks", PARTLY, section)
    return Verdict(claim, measured, FAILS, section)


def interactive_rate(step: dict | None, section: str) -> Verdict:
    """Abstract, Sec. 4: the method handles self-collision at interactive rates; the 24K curtain of Fig. 7.
    holds: a whole step (detection and response) of a cloth of at least the paper's 24K particles in at most
    1/30 s; in part: within 0.1 s; does not hold: slower."""
    claim = "The 24K curtain with self-collision runs at interactive rates (abstract, Fig. 7)"
    if not step or step.get("simulator"):
        return Verdict(claim, "no GPU run of the cloth step (simulator times are not GPU times)", UNMEASURED, section)
    if step["n"] < PAPER_SIZES:
        return Verdict(claim, f"the step was timed at n = {step['n']} only, below the paper's 24K", UNMEASURED,
                       section)
    ms = step["step_ms_median"]
    measured = f"{_step_where(step)}: {ms:.3g} ms a step, detection and response included ({1000 / ms:.0f} steps a second)"
    if ms <= INTERACTIVE_MS:
        return Verdict(claim, measured, HOLDS, section)
    return Verdict(claim, measured, PARTLY if ms <= SLOW_MS else FAILS, section)


# ------------------------------------------------------------------ 8. the quadtree ------------------------

def _large(quad: dict | None):
    """The quadtree study's records at n >= LARGE_N, or a reason why there are none."""
    if not quad or not quad.get("records"):
        return None, "the quadtree was not studied in this run"
    big = [r for r in quad["records"] if r["n"] >= LARGE_N]
    if not big:
        top = max(r["n"] for r in quad["records"])
        return None, f"studied up to n = {top} only (the claim is about large scenes: about 96K and up)"
    return big, ""


def _best_at(quad, n):
    rs = [r for r in quad["records"] if r["n"] == n]
    return min(rs, key=lambda r: r["frame_ms"]) if rs and all(r.get("frame_ms") for r in rs) else None


def quadtree_culls(quad: dict | None, section: str) -> Verdict:
    """Sec. 2.1: in large scenes the quadtree culls the regions that cannot collide, so the pair tests run on a
    small set.  On a large frame where part of the cloth lies on itself: holds: at least half of the particles
    are culled at every large n and the hierarchy's best frame beats the balanced pass over all particles by
    10%; in part: it culls but is not faster (or no GPU time); does not hold: it culls less than half."""
    claim = "In large scenes the quadtree culls most of the cloth before the pair tests (Sec. 2.1)"
    big, why = _large(quad)
    if big is None:
        return Verdict(claim, why, UNMEASURED, section)
    parts, verdicts = [], []
    for n in sorted({r["n"] for r in big}):
        rs = [r for r in big if r["n"] == n]
        cull = 1 - rs[0]["flagged"] / n
        text = f"n = {n}: {100 * cull:.0f}% culled ({rs[0]['flagged']} particles flagged, {100 * quad['contact_share']:.0f}% of the cloth folded over)"
        best = _best_at(quad, n)
        bal = next((b["frame_ms"] for b in quad.get("balanced", []) if b["n"] == n), None)
        if cull < CULLS:
            verdicts.append(FAILS)
        elif best is None or bal is None or quad.get("simulator"):
            verdicts.append(PARTLY)
            text += "; no GPU time"
        else:
            text += f"; {best['frame_ms']:.3g} ms a frame (leaf {best['leaf_size']}) against {bal:.3g} ms balanced"
            verdicts.append(HOLDS if bal >= FASTER * best["frame_ms"] else PARTLY)
        parts.append(text)
    measured = f"on {quad['device']}: " + "; ".join(parts)
    verdict = FAILS if FAILS in verdicts else PARTLY if PARTLY in verdicts else HOLDS
    return Verdict(claim, measured, verdict, section)


def quadtree_update(quad: dict | None, section: str) -> Verdict:
    """Sec. 2.1: the tree is fixed; each step only refits its boxes bottom-up, which is cheap.  holds: the refit is
    at most a tenth of the hierarchy's best frame at every large n; in part: at most 30%; does not hold: more."""
    claim = "The quadtree's per-step update (a bottom-up refit of a fixed tree) is cheap (Sec. 2.1)"
    big, why = _large(quad)
    if big is None:
        return Verdict(claim, why, UNMEASURED, section)
    if quad.get("simulator"):
        return Verdict(claim, "no GPU time (simulator times are not GPU times)", UNMEASURED, section)
    shares = []
    for n in sorted({r["n"] for r in big}):
        best = _best_at(quad, n)
        shares.append((n, best["stage_ms"]["refit"], best["frame_ms"]))
    measured = f"on {quad['device']}: " + "; ".join(f"n = {n}: refit {a:.3g} ms of a {b:.3g} ms frame ({100 * a / b:.0f}%)"
                                                    for n, a, b in shares)
    worst = max(a / b for _, a, b in shares)
    return Verdict(claim, measured, HOLDS if worst <= CHEAP else PARTLY if worst <= NOT_CHEAP else FAILS, section)


def quadtree_depth(quad: dict | None, section: str) -> Verdict:
    """Sec. 3.3: traversing the tree too deep costs more preprocessing than it saves, so its depth is a threshold
    to tune.  Per large n, the frame time against the leaf size (the depth at which traversal stops and a
    particle tests the block's particles directly; leaf 1 is the deepest): holds: at every large n the deepest
    traversal is at least 10% slower than the best depth; in part: at some; does not hold: the deepest is best."""
    claim = "Traversing the quadtree too deep costs more than it saves: its depth is a threshold to tune (Sec. 3.3)"
    big, why = _large(quad)
    if big is None:
        return Verdict(claim, why, UNMEASURED, section)
    if quad.get("simulator"):
        return Verdict(claim, "no GPU time (simulator times are not GPU times)", UNMEASURED, section)
    parts, worse = [], []
    for n in sorted({r["n"] for r in big}):
        rs = sorted((r for r in big if r["n"] == n), key=lambda r: r["leaf_size"])
        if len(rs) < 2:
            continue
        deepest, best = rs[0], min(rs, key=lambda r: r["frame_ms"])
        parts.append(f"n = {n}: " + ", ".join(f"leaf {r['leaf_size']} {r['frame_ms']:.3g} ms" for r in rs)
                     + f" (best leaf {best['leaf_size']})")
        worse.append(deepest["frame_ms"] >= FASTER * best["frame_ms"])
    if not worse:
        return Verdict(claim, "fewer than two depths timed at a large n", UNMEASURED, section)
    measured = f"on {quad['device']}: " + "; ".join(parts)
    return Verdict(claim, measured, HOLDS if all(worse) else PARTLY if any(worse) else FAILS, section)
