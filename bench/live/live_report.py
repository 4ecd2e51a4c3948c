"""The report of `bench.live.bench_live`: the issue's targets checked against the summary, and the
markdown snippet for BENCHMARKS.md."""

from __future__ import annotations

from bench.live.live_markers import INPUTS, MARKER_SETS
from solver.horizon import HorizonSettings


def pick(summary: list[dict], **keys) -> dict:
    for s in summary:
        if all(s.get(k) == v for k, v in keys.items()):
            return s
    return {}


def targets(summary: list[dict]) -> list[dict]:
    """Issue 4's accuracy targets on held-out walking (subject and behaviour "all" = walk),
    and issue 17's floor: live below the yardstick in joint position and angle."""
    def at(markers, inp, method):
        return pick(summary, subject="all", behaviour="walk", markers=markers, input=inp,
                    method=method)

    out = []

    def check(text, value, met):
        out.append({"target": text, "value": value, "met": None if met is None else bool(met)})

    clean, pca = at("six", "clean", "live"), at("six", "clean", "pca-ik")
    if clean:
        check("six clean: joint position <= 2.0 cm", f"{clean['cm']:.2f} cm", clean["cm"] <= 2.0)
        check("six clean: angle (moving joints) <= 12 deg", f"{clean['deg']:.1f} deg "
              f"(observable joints {clean['deg_obs']:.1f} deg)", clean["deg"] <= 12.0)
        check("six clean: jitter 0.7-1.2 x truth", f"{clean['jitter']:.2f}",
              0.7 <= clean["jitter"] <= 1.2)
        if pca:
            check("six clean: angle below pca-ik's", f"{clean['deg']:.1f} vs {pca['deg']:.1f} deg",
                  clean["deg"] < pca["deg"])
    for markers in ("six", "dense"):
        c, d = at(markers, "clean", "live"), at(markers, "damaged", "live")
        if not (c and d):
            continue
        check(f"{markers} damaged: joint position <= 1.5 x clean",
              f"{d['cm']:.2f} vs 1.5 x {c['cm']:.2f} cm", d["cm"] <= 1.5 * c["cm"])
        check(f"{markers} damaged: angle <= 1.5 x clean",
              f"{d['deg']:.1f} vs 1.5 x {c['deg']:.1f} deg", d["deg"] <= 1.5 * c["deg"])
        p = at(markers, "damaged", "pca-ik")
        if p:
            check(f"{markers} damaged: joint position below pca-ik's",
                  f"{d['cm']:.2f} vs {p['cm']:.2f} cm", d["cm"] < p["cm"])
            check(f"{markers} damaged: angle below pca-ik's",
                  f"{d['deg']:.1f} vs {p['deg']:.1f} deg", d["deg"] < p["deg"])
        per_frame = [m for m in ("ik", "pca-ik") if at(markers, "damaged", m)]
        if per_frame:
            others = ", ".join(f"{m} {at(markers, 'damaged', m)['hand_cm']:.1f}"
                               for m in per_frame)
            check(f"{markers} damaged: blacked-out hand (cm, reported; below per-frame's)",
                  f"live {d['hand_cm']:.1f} vs {others}",
                  all(d["hand_cm"] < at(markers, "damaged", m)["hand_cm"] for m in per_frame))
    for markers in ("six", "dense"):
        for inp in INPUTS:
            lv, ys = at(markers, inp, "live"), at(markers, inp, "yardstick")
            if lv and ys:
                check(f"{markers} {inp}: live below the yardstick (issue 17)",
                      f"{lv['cm']:.2f} vs {ys['cm']:.2f} cm, {lv['deg']:.1f} vs "
                      f"{ys['deg']:.1f} deg", lv["cm"] < ys["cm"] and lv["deg"] < ys["deg"])
    return out


def cell(s: dict, key: str, fmt: str) -> str:
    return format(s[key], fmt) if key in s else "-"


def markdown(summary, target_rows, c3d, timing, behaviours, command, frames,
             live: HorizonSettings) -> str:
    lines = ["### Live accuracy (issue 4)", "", f"    {command}", "",
             f"Held-out walking, {frames} frames at 30 fps (leave-subject-out, "
             "module docstring of `bench/live/bench_live.py`); live: `HorizonSettings` "
             f"(window {live.window}, {live.iterations} iterations, lag {live.lag})"
             + ("; yardstick: issue 17's per-frame PCA-IK floor (`bench/yardstick.py`)"
                if any(s.get("method") == "yardstick" for s in summary) else "") + ".", "",
             "| markers | input | method | joint position | angle (moving) | angle (observable) "
             "| jitter / truth | toe skate (truth) | hand in blackout | marker residual | "
             "time/frame |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for behaviour in behaviours:
        if behaviour != "walk":
            lines.append(f"| **{behaviour}** | | | | | | | | | | |")
        for s in summary:
            if s["subject"] != "all" or s["behaviour"] != behaviour:
                continue
            lines.append(
                f"| {s['markers']} | {s['input']} | {s['method']} | {cell(s, 'cm', '.2f')} cm "
                f"| {cell(s, 'deg', '.1f')}° | {cell(s, 'deg_obs', '.1f')}° "
                f"| {cell(s, 'jitter', '.2f')} | {cell(s, 'skate_cm', '.2f')} "
                f"({cell(s, 'skate_truth_cm', '.2f')}) cm | {cell(s, 'hand_cm', '.1f')} cm "
                f"| {cell(s, 'marker_cm', '.2f')} cm | {cell(s, 'ms_per_frame', '.0f')} ms |")
    lines += ["", "Live step time (one core; the speed benchmark is elsewhere): " + "; ".join(
        f"{k} p50 {v['p50_ms']:.1f} ms, p99 {v['p99_ms']:.1f} ms" for k, v in timing.items()),
        "", "Per held-out subject, live (joint position / angle moving / observable):", "",
        "| subject | six clean | six damaged | dense clean | dense damaged |",
        "|---|---|---|---|---|"]
    for subject in sorted({s["subject"] for s in summary} - {"all"}):
        cells = []
        for markers in MARKER_SETS:
            for inp in INPUTS:
                s = pick(summary, subject=subject, behaviour="walk", markers=markers,
                         input=inp, method="live")
                cells.append(f"{s['cm']:.2f} cm / {s['deg']:.1f}° / {s['deg_obs']:.1f}°"
                             if s else "-")
        lines.append(f"| {subject} | " + " | ".join(cells) + " |")
    lines += ["", "Targets (held-out walking, live):", "", "| target | measured | met |",
              "|---|---|---|"]
    for t in target_rows:
        met = "-" if t["met"] is None else ("yes" if t["met"] else "**no**")
        lines.append(f"| {t['target']} | {t['value']} | {met} |")
    if c3d:
        lines += ["", "Real C3D through the live solver (cmu41.toml, bundled skeleton, default "
                  "model; no ground truth):", "",
                  "| file | frames fed | observed markers | residual p50 | residual p90 "
                  "| step p50 / p99 | ran through |", "|---|---|---|---|---|---|---|"]
        for r in c3d:
            lines.append(f"| {r['file']} | {r['frames']} (every {r['every']}th of "
                         f"{r['source_frames']} at {r['source_fps']:g} Hz) "
                         f"| {100 * r['observed']:.0f} % | {r['residual_cm_p50']:.2f} cm "
                         f"| {r['residual_cm_p90']:.2f} cm | {r['live_ms_p50']:.0f} / "
                         f"{r['live_ms_p99']:.0f} ms | {'yes' if r['ran_through'] else 'no'} |")
    return "\n".join(lines) + "\n"
