"""The verdict rules on simulated cloth: what the particles catch (Section 3), Table 1 and its distortion
(Section 4), the triangles of the simulated mesh, and the time step (Section 9).

Each rule takes the records a task wrote (``validation.report.tasks``) and returns a ``Verdict``; the thresholds
are named constants with their reasons.  Penetration counts the true triangle collisions between elements no
spring joins (``penetrations_far``; records from before that split count them all): the method never reports
spring partners, so the collisions of a fold's own neighbours are out of its reach by design and are shown
beside, not judged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from validation.report.verdict_core import (CLAIMED, FAILS, HOLDS, PARTLY, UNMEASURED, Verdict, fmt, runs_text)

A_LITTLE = 0.5  # "a little penetration": fewer than half the particles that could fall through did
RARE = 0.1  # "false detections are rare": at most one reported pair in ten joins no true collision's patches
# Distortion: a run's final shape against the run in the paper's good band (R nearest GOOD_REFERENCE), per
# particle, in units of L.  Cloth with contact is chaotic, so two good runs differ too: a run is distorted where
# it differs from the reference by ABOVE_NOISE times the good band's own spread, and visibly (a particle moved
# by half a spring is visible on Fig. 7's 160 columns; a quarter of one, over half the cloth, moves all of it)
GOOD_REFERENCE = 0.35
ABOVE_NOISE = 2.0
VISIBLE_LOCAL = 0.5  # L: the 95th percentile particle's displacement that counts as a local distortion
VISIBLE_GLOBAL = 0.25  # L: the median particle's displacement that counts as a distortion of the whole cloth
RIGHT_ANGLE_TOL = 0.5  # degrees: "acute or right" within rounding
DEGENERATE = 150.0  # degrees: the near-flat obtuse triangles Fig. 11(a) warns of


# ------------------------------------------------------------------ 3. triangle truth ----------------------

def no_collision_missed(truth_records, section: str) -> Verdict:
    """'At R ~ 0.353 L every collision is detected, as the experiments confirm' (Sec. 3.1).

    Counted over the true triangle collisions between elements that no spring joins, at the smallest R/L >=
    sqrt(2)/4 of the run, per scene, two ways: caught by the colliding elements' own particles (Fig. 9's
    argument: ``far_caught_own``), and by their 1-ring neighbourhoods (``far_caught_patch``).  Judged on the own
    particles: holds: they catch every one in every scene; holds in part: in some scenes; does not hold: every
    scene misses some.  The neighbourhoods' count is context, not credit: they catch every collision at R/L =
    0.25 too, a radius the paper says penetrates.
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


def false_alarms_rare(truth_records, section: str) -> Verdict:
    """Fig. 10: spheres can meet where the surfaces do not; the paper treats those as collisions on purpose and
    implies they are rare.  Per scene at the smallest R/L >= sqrt(2)/4: the share of reported pairs that join
    the 1-ring patches of no true collision.  holds: at most ``RARE`` in every scene; in part: in some; does not
    hold: in none.  The shares at every R/L are given: they grow with R."""
    claim = "False detections (Fig. 10: the spheres meet, the surfaces do not) are rare"
    at = [r for r in truth_records if r["R_over_L"] >= CLAIMED - 1e-9 and r.get("reported")]
    if not at:
        return Verdict(claim, "no reported pair at R >= sqrt(2)/4", UNMEASURED, section)
    r_at = min(r["R_over_L"] for r in at)
    rows = [r for r in at if r["R_over_L"] == r_at]
    share = {r["scene"]: r["false_alarms"] / r["reported"] for r in rows}
    trend = "; ".join(f"{scene}: " + ", ".join(f"{100 * r['false_alarms'] / r['reported']:.0f}% at {fmt(r['R_over_L'])}"
                                                for r in sorted(truth_records, key=lambda r: r["R_over_L"])
                                                if r["scene"] == scene and r.get("reported"))
                      for scene in share)
    measured = (f"at R/L = {r_at:.4f}, reported pairs joining no true collision's patches: "
                + ", ".join(f"{100 * s:.1f}% ({sc})" for sc, s in share.items())
                + f" (rare: at most {100 * RARE:g}%); against R/L: {trend}")
    rare = [s for s in share.values() if s <= RARE]
    return Verdict(claim, measured, HOLDS if len(rare) == len(share) else PARTLY if rare else FAILS, section)


def stiff_springs(truth_records, section: str) -> Verdict:
    """Sec. 3.1, Fig. 11: springs stiff in stretch keep any spring from over-stretching enough to let a collision
    slip between particles.  Stretched by s, Fig. 9's worst case needs R >= (sqrt(2)/4)(1 + s) L.  Per truth
    scene (run without response): its largest structural strain against its limit, and the collisions between
    elements no spring joins that the own particles catch at sqrt(2)/4 against those caught at the smallest swept
    R covering the strain.  holds: no scene over-stretches; does not hold: a scene over-stretches and the radius
    covering its stretch catches collisions sqrt(2)/4 missed (misses the stretch caused); in part: a scene
    over-stretches but no miss is traced to it.  Misses that remain at the covering radius have another cause
    (Section 2: crossing hypotenuses need L/2) and are said, not charged to the springs."""
    claim = "Stiff springs keep the cloth from over-stretching enough to let collisions slip through (Sec. 3.1)"
    scenes = dict.fromkeys(r["scene"] for r in truth_records if r.get("max_strain") is not None)
    if not scenes:
        return Verdict(claim, "the truth runs did not record their strain", UNMEASURED, section)
    parts, caused, over = [], [], []
    for scene in scenes:
        rs = sorted((r for r in truth_records if r["scene"] == scene), key=lambda r: r["R_over_L"])
        strain = max(r["max_strain"] for r in rs)
        limit = max(r.get("stretch_limit", 0.1) for r in rs)
        need = CLAIMED * (1 + strain)
        at = next((r for r in rs if r["R_over_L"] >= CLAIMED - 1e-9), None)
        cover = next((r for r in rs if r["R_over_L"] >= need - 1e-9), None)
        text = f"{scene}: largest strain {100 * strain:.1f}% (limit {100 * limit:g}%), covered from R = {need:.3f} L"
        if strain > limit:
            over.append(scene)
        if at is not None and cover is not None and at["far_true"]:
            text += (f"; own particles caught {at['far_caught_own']} of {at['far_true']} at R/L {fmt(at['R_over_L'])}, "
                     f"{cover['far_caught_own']} at {fmt(cover['R_over_L'])}")
            if strain > limit and cover["far_caught_own"] > at["far_caught_own"]:
                caused.append(scene)
            if cover["far_caught_own"] < cover["far_true"]:
                text += f" ({cover['far_true'] - cover['far_caught_own']} missed there for another reason)"
        parts.append(text)
    measured = "; ".join(parts)
    if caused:
        return Verdict(claim, measured + f": springs over-stretch in {', '.join(over)}, and the stretch costs "
                       f"collisions in {', '.join(caused)}", FAILS, section)
    if over:
        return Verdict(claim, measured + f": springs over-stretch in {', '.join(over)}, no miss traced to it", PARTLY,
                       section)
    return Verdict(claim, measured, HOLDS, section)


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
LITTLE, GOOD, LOCAL, SEVERE = TABLE1


def paper_band(r_over_l: float) -> Band:
    return next(b for b in TABLE1 if b.holds(r_over_l))


def penetrations(rec: dict) -> int:
    """True triangle collisions between elements no spring joins (all of them in records from before the split)."""
    return rec.get("penetrations_far", rec["penetrations"])


def penetrated(rec: dict) -> bool:
    return penetrations(rec) > 0 or rec.get("fell_through", 0) > 0


def had_contact(rec: dict) -> bool:
    """A run whose cloth never touched itself says nothing about a radius."""
    return penetrated(rec) or rec.get("detected_pairs", 0) > 0


def leak_fraction(rec: dict) -> float | None:
    """Of the drape's falling particles over the table, the fraction that ended below it."""
    if rec.get("over_table"):
        return rec["fell_through"] / rec["over_table"]
    return None


def band_rows(records, band: Band):
    return [r for r in records if band.holds(r["R_over_L"]) and had_contact(r)]


def shape_noise(records, scene: str) -> tuple[float, float] | None:
    """(median, 95th percentile) displacement over L of the good band's other runs from its reference run: how
    much two runs the paper calls good differ (the chaos of contact), or None without two good runs."""
    good = [r for r in records if r["scene"] == scene and GOOD.holds(r["R_over_L"])
            and r.get("dev_median_over_L") is not None and r.get("dev_reference_R") is not None
            and abs(r["R_over_L"] - r["dev_reference_R"]) > 1e-9]
    if not good:
        return None
    return (float(np.median([r["dev_median_over_L"] for r in good])),
            float(np.median([r["dev_p95_over_L"] for r in good])))


def distortion_of(rec: dict, noise: tuple[float, float]) -> str:
    """'none', 'local' or 'global': how far a run's final shape is from the good band's reference, against the
    good band's own spread (``noise``) and what is visible."""
    if rec["dev_median_over_L"] >= max(ABOVE_NOISE * noise[0], VISIBLE_GLOBAL):
        return "global"
    if rec["dev_p95_over_L"] >= max(ABOVE_NOISE * noise[1], VISIBLE_LOCAL):
        return "local"
    return "none"


def _distortions(rows, records) -> tuple[list, list]:
    """([(run, 'none' | 'local' | 'global')], scenes without a distortion measure)."""
    out, missing = [], []
    for r in rows:
        noise = shape_noise(records, r["scene"])
        if noise is None or r.get("dev_median_over_L") is None:
            missing.append(r["scene"])
            continue
        out.append((r, distortion_of(r, noise)))
    return out, sorted(set(missing))


def _distortion_text(judged, records) -> str:
    parts = []
    for scene in dict.fromkeys(r["scene"] for r, _ in judged):
        noise = shape_noise(records, scene)
        rs = ", ".join(f"R/L {fmt(r['R_over_L'])}: median {r['dev_median_over_L']:.2f} L, 95th percentile "
                       f"{r['dev_p95_over_L']:.2f} L ({kind})" for r, kind in judged if r["scene"] == scene)
        parts.append(f"{scene} against its run at R/L {fmt(judged[0][0]['dev_reference_R'])} ({rs}; two good runs "
                     f"differ by {noise[0]:.2f} L median, {noise[1]:.2f} L 95th percentile)")
    return "final shapes " + "; ".join(parts)


def table1_band(records, band: Band, section: str) -> Verdict:
    """One row of Table 1 against the sweep's runs in that band (runs with contact only).

    a little penetration: every run penetrates, and in none did half the falling layer go through;
    good: no run penetrates;
    local distortion: no run penetrates, and every run's final shape differs from the good band's reference
    somewhere (its 95th percentile particle) beyond the good band's own spread, but not over most of the cloth;
    severe distortion: no run penetrates, and most of every run's cloth (its median particle) is displaced.
    A distortion measured against the good band cannot follow 2R by construction: a larger sphere moves the
    final shape only as far as the dynamics carry it.
    """
    claim = f"Table 1: {band.name} gives '{band.effect}'"
    rows = band_rows(records, band)
    if not rows:
        swept = [r for r in records if band.holds(r["R_over_L"])]
        return Verdict(claim, "no run with contact in this band" if swept else "no radius of this band was swept",
                       UNMEASURED, section)
    leaking = [r for r in rows if penetrated(r)]
    clean = [r for r in rows if not penetrated(r)]
    worst = max(rows, key=penetrations)
    if band.penetration:
        a_lot = [r for r in leaking if (leak_fraction(r) or 0.0) >= A_LITTLE]
        measured = (f"{len(leaking)} of {len(rows)} runs penetrate (at most {penetrations(worst)} triangle "
                    f"collisions between elements no spring joins, {worst['scene']} at R/L {fmt(worst['R_over_L'])})")
        if a_lot:
            measured += "; not a little: " + ", ".join(
                f"{r['fell_through']} of {r['over_table']} falling particles went through ({r['scene']}, "
                f"R/L {fmt(r['R_over_L'])})" for r in a_lot)
        if not leaking:
            return Verdict(claim, measured, FAILS, section)
        return Verdict(claim, measured, HOLDS if len(leaking) == len(rows) and not a_lot else PARTLY, section)
    measured = f"{len(clean)} of {len(rows)} runs free of penetration"
    if leaking:
        measured += f"; penetration in {runs_text(leaking)} (up to {penetrations(worst)} triangle collisions)"
    if band is GOOD:
        return Verdict(claim, measured, HOLDS if not leaking else (PARTLY if clean else FAILS), section)
    judged, missing = _distortions(rows, records)
    if not judged:
        return Verdict(claim, measured + "; no distortion measured (no two runs in the good band to compare with)",
                       UNMEASURED, section)
    measured += "; " + _distortion_text(judged, records)
    if missing:
        measured += f" ({', '.join(missing)} not compared)"
    kinds = [k for _, k in judged]
    if band is LOCAL:
        if all(k == "local" for k in kinds) and not leaking:
            return Verdict(claim, measured, HOLDS, section)
        if all(k == "none" for k in kinds):
            return Verdict(claim, measured + ": no more distortion than between two good runs", FAILS, section)
        return Verdict(claim, measured, PARTLY, section)
    if all(k == "global" for k in kinds) and not leaking:
        return Verdict(claim, measured, HOLDS, section)
    if all(k == "none" for k in kinds):
        return Verdict(claim, measured + ": no more distortion than between two good runs", FAILS, section)
    return Verdict(claim, measured, PARTLY, section)


def best_band(records, section: str) -> Verdict:
    """'Simulation and detection are best with R in [0.3 L, 0.4 L)' (Sec. 3.1): per scene swept on both sides,
    the band is best when it is free of penetration while a smaller R penetrates and a larger one distorts
    (beyond two good runs' spread).  holds: so in every such scene; in part: the band is clean but only one side
    is worse, or only in some scenes; does not hold: the band penetrates, or nothing on either side is worse."""
    claim = "Simulation and detection are best with R in [0.3 L, 0.4 L) (Sec. 3.1)"
    rows = [r for r in records if had_contact(r)]
    verdicts, parts = [], []
    for scene in dict.fromkeys(r["scene"] for r in rows):
        rs = [r for r in rows if r["scene"] == scene]
        good = [r for r in rs if GOOD.holds(r["R_over_L"])]
        below = [r for r in rs if r["R_over_L"] < GOOD.lo]
        above = [r for r in rs if r["R_over_L"] >= GOOD.hi]
        if not good or not below or not above:
            continue
        good_clean = not any(penetrated(r) for r in good)
        below_worse = any(penetrated(r) for r in below)
        judged, _ = _distortions(above, records)
        above_worse = any(k != "none" for _, k in judged) or any(penetrated(r) for r in above)
        parts.append(f"{scene}: the band {'is' if good_clean else 'is not'} free of penetration, R < 0.3 L "
                     f"{'penetrates' if below_worse else 'does not penetrate'}, R >= 0.4 L "
                     + ("distorts" if above_worse else "does not distort" if judged else "has no distortion measure"))
        verdicts.append(HOLDS if good_clean and below_worse and above_worse else
                        FAILS if not good_clean or not (below_worse or above_worse) else PARTLY)
    if not verdicts:
        return Verdict(claim, "no scene swept below, inside and above the band with contact", UNMEASURED, section)
    measured = "; ".join(parts)
    if all(v == HOLDS for v in verdicts):
        return Verdict(claim, measured, HOLDS, section)
    if all(v == FAILS for v in verdicts):
        return Verdict(claim, measured, FAILS, section)
    return Verdict(claim, measured, PARTLY, section)


def first_clean_radius(records, scene: str) -> float | None:
    """The smallest swept R/L from which every larger one of the scene is free of penetration."""
    rs = sorted((r for r in records if r["scene"] == scene), key=lambda r: r["R_over_L"])
    leaking = [r["R_over_L"] for r in rs if penetrated(r)]
    clean = [r["R_over_L"] for r in rs if not leaking or r["R_over_L"] > max(leaking)]
    return min(clean) if clean else None


def penetration_falls(records, scene: str) -> str:
    """One sentence: does the scene's penetration fall from above zero to zero as R grows?"""
    rs = sorted((r for r in records if r["scene"] == scene), key=lambda r: r["R_over_L"])
    pens = [penetrations(r) for r in rs]
    clean_from = first_clean_radius(records, scene)
    said = ", ".join(f"{p} at {fmt(r['R_over_L'])}" for p, r in zip(pens, rs))
    if pens and pens[0] > 0 and clean_from is not None:
        return f"{scene}: penetration falls from {pens[0]} to 0 as R grows, free from R/L = {fmt(clean_from)} ({said})"
    if pens and pens[0] == 0:
        return f"{scene}: no penetration even at the smallest R/L ({said})"
    return f"{scene}: penetration does not fall to 0 within the swept radii ({said})"


def triangle_angles(records, section: str) -> Verdict:
    """Fig. 11: splitting each quad along its shorter diagonal makes only acute or right triangles, so no near-180
    degree triangle forms.  Measured on the final shapes of the sweep's runs, each quad split along its shorter
    diagonal there (``max_angle_split_deg``; the fixed rest split, which the mesh keeps, beside it): holds: no
    angle above 90 degrees (within ``RIGHT_ANGLE_TOL``); in part: obtuse but below ``DEGENERATE``; does not
    hold: a near-flat triangle."""
    claim = "The shorter-diagonal split gives only acute or right triangles in the simulated cloth (Fig. 11)"
    rows = [r for r in records if r.get("max_angle_split_deg") is not None]
    if not rows:
        return Verdict(claim, "no final shape's angles were measured", UNMEASURED, section)
    worst = max(rows, key=lambda r: r["max_angle_split_deg"])
    fixed = max(rows, key=lambda r: r.get("max_angle_deg") or 0)
    share = max(r.get("obtuse_share_split", 0.0) for r in rows)
    a = worst["max_angle_split_deg"]
    measured = (f"over the final shapes of {len(rows)} runs, split along each quad's shorter diagonal there, the "
                f"largest angle is {a:.1f} degrees ({worst['scene']} at R/L {fmt(worst['R_over_L'])}; at most "
                f"{100 * share:.2g}% of a run's triangles obtuse); the mesh's fixed rest split reaches "
                f"{fixed.get('max_angle_deg', float('nan')):.1f} degrees")
    if a <= 90 + RIGHT_ANGLE_TOL:
        return Verdict(claim, measured, HOLDS, section)
    if a < DEGENERATE:
        return Verdict(claim, measured + f": obtuse, but none near 180 degrees (all below {DEGENERATE:g})", PARTLY,
                       section)
    return Verdict(claim, measured + ": a near-flat triangle formed", FAILS, section)


# ------------------------------------------------------------------ 9. the time step -----------------------

def time_step(records, section: str) -> Verdict:
    """Sec. 3.3: too large a time step distorts the simulation and, by over-stretching springs, misses
    collisions.  ``records``: one scene at one R run over the same simulated time at several dt, each with its
    penetrations (true triangle collisions between elements no spring joins), strain, freezes and end overlaps,
    and its final shape against the smallest dt's (``dev_p95_over_L``).  holds: the smallest dt is clean and a
    larger one both misses (penetrates, freezes or overlaps) and distorts (over-stretches, or its shape moves
    visibly); in part: a larger dt does one of the two; does not hold: no dt swept does either."""
    claim = "Too large a time step distorts the cloth and misses collisions through over-stretched springs (Sec. 3.3)"
    rs = sorted(records or [], key=lambda r: r["dt"])
    if len(rs) < 2:
        return Verdict(claim, "fewer than two time steps were run", UNMEASURED, section)
    base = rs[0]

    def misses(r):
        return penetrations(r) > 0 or r["frozen_after_step_10"] > 0 or r["end_overlaps_total"] > 0

    def distorts(r):
        return r["max_strain"] > r["stretch_limit"] or (r.get("dev_p95_over_L") or 0.0) >= VISIBLE_LOCAL

    rows = "; ".join(f"dt = 1/{1 / r['dt']:.0f} s: {penetrations(r)} penetrations, {r['frozen_after_step_10']} "
                     f"frozen, {r['end_overlaps_total']} end overlaps, strain {100 * r['max_strain']:.1f}%"
                     + (f", shape {r['dev_p95_over_L']:.2f} L from the smallest dt's (95th percentile)"
                        if r.get("dev_p95_over_L") is not None else "") for r in rs)
    measured = f"{base['scene']} at R/L {fmt(base['R_over_L'])}, {base['sim_time']:g} s of simulated time: {rows}"
    if misses(base) or distorts(base):
        return Verdict(claim, measured + ": even the smallest dt misses or distorts, so dt is not the cause",
                       PARTLY if any(misses(r) and distorts(r) for r in rs[1:]) else FAILS, section)
    larger = rs[1:]
    both = [r for r in larger if misses(r) and distorts(r)]
    if both:
        over = [r for r in both if r["max_strain"] > r["stretch_limit"]]
        measured += (f"; from dt = 1/{1 / both[0]['dt']:.0f} s it misses and distorts"
                     + (", over-stretched" if over else ", without over-stretching beyond the limit"))
        return Verdict(claim, measured, HOLDS, section)
    if any(misses(r) or distorts(r) for r in larger):
        return Verdict(claim, measured + ": a larger dt does one of the two, not both", PARTLY, section)
    return Verdict(claim, measured + ": every time step swept stays clean", FAILS, section)
