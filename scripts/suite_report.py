#!/usr/bin/env python3
"""Assemble results/suite/REPORT.md from the suite's eval folders (scripts/suite.sh).

Standard library only. Every table of each eval's summary.md, one comparison table of Wh/km
(all / tail / head / cross) per case with the paper's values beside ours where the paper has
that case (GeoWind2Plan, Table "large_experiment": blocks A at 2, 4, 8 m/s, B and E at 4 m/s;
its cities are not ours, so only the pattern is comparable), the corridor study, the machine,
the versions and the runtimes.
"""
import argparse
import re
import csv
import datetime
import json
import platform
import subprocess
from pathlib import Path

# Paper means, Wh/km: (all, tail, head, cross) per method.
PAPER = {
    "A_2_270": {"gt": (12.4, 11.3, 13.2, 12.5), "agnostic": (12.7, 11.7, 13.7, 12.7),
                "profile": (12.6, 11.4, 13.4, 12.6), "ours": (12.5, 11.3, 13.3, 12.5)},
    "A_4_270": {"gt": (12.3, 10.2, 13.7, 12.4), "agnostic": (13.3, 11.0, 15.4, 13.0),
                "profile": (12.8, 10.6, 14.6, 12.8), "ours": (12.5, 10.2, 14.0, 12.6)},
    "A_8_270": {"gt": (12.5, 8.5, 15.2, 12.6), "agnostic": (15.7, 10.3, 21.5, 14.9),
                "profile": (14.1, 9.2, 18.1, 14.0), "ours": (13.2, 8.6, 16.4, 13.2)},
    "B_4_270": {"gt": (12.3, 9.6, 14.1, 12.4), "agnostic": (13.6, 10.4, 16.6, 13.2),
                "profile": (12.9, 10.1, 15.1, 12.9), "ours": (12.6, 9.8, 14.5, 12.6)},
    "E_4_270": {"gt": (12.2, 8.9, 14.3, 12.4), "agnostic": (14.0, 9.8, 18.1, 13.5),
                "profile": (12.7, 9.1, 15.2, 12.7), "ours": (12.5, 9.0, 14.9, 12.6)},
}
PAPER_CORRIDOR = {("gt", "full"): 12.3, ("ours", "full"): 12.5, ("ours", "0.5"): 12.4,
                  ("ours", "0.2"): 12.4, ("ours", "0.1"): 12.4, ("agnostic", "full"): 13.3}
REGIMES = ["all", "tail", "head", "cross"]


def read_summary(d: Path):
    p = d / "summary.csv"
    if not p.is_file():
        return None
    rows = {}
    for r in csv.DictReader(p.open()):
        rows[(r["regime"], r["method"])] = r
    return rows


def verdicts(s, case):
    """Issue 8's verdict lines for one case: per regime, whether ours < profile < agnostic held
    (mean CFD Wh/km over the missions every method solved), ours' share of the ground truth's
    saving (goal >= 0.90) and ours' overhead vs ground truth (goal <= 1 % at 4 m/s and <= 3 % at
    8 m/s, all regimes), whatever they are."""
    speed = case.split("_")[1] if case.count("_") >= 2 else ""
    goal = 3.0 if speed == "8" else 1.0
    out = ["Verdicts (goals of issue 8):", "",
           "| regime | ours < profile < agnostic | ours' share of gt saving (goal ≥ 0.90) | "
           f"ours' overhead vs gt (goal ≤ {goal:g} % over all regimes) |",
           "|---|---|---:|---:|"]
    for g in REGIMES:
        o, p, a = (s.get((g, m)) for m in ("ours", "profile", "agnostic"))
        if o is None:
            continue
        wh = {m: float(r["wh_per_km_mean"]) for m, r in (("ours", o), ("profile", p),
                                                        ("agnostic", a)) if r is not None}
        if len(wh) == 3:
            order = "yes" if wh["ours"] < wh["profile"] < wh["agnostic"] else (
                f"no (ours {wh['ours']:.2f}, profile {wh['profile']:.2f}, "
                f"agnostic {wh['agnostic']:.2f})")
        else:
            order = "– (a method was not run)"
        share = o.get("share_of_gt_saving")
        met = ""
        try:
            met = " (met)" if float(share) >= 0.9 else " (not met)"
        except (TypeError, ValueError):
            pass
        over = o.get("overhead_vs_gt_pct")
        over_s = fmt(over, 2) + " %" if over not in (None, "") else "–"
        if g == "all" and over not in (None, ""):
            over_s += " (met)" if float(over) <= goal else " (not met)"
        out.append(f"| {g} | {order} | {fmt(share, 3)}{met} | {over_s} |")
    return out


def overview(lines):
    """One row per evaluated case, read back from the verdict tables of the report's case
    sections (fresh or carried over): whether ours < profile < agnostic held and ours' share of
    the ground-truth saving, per regime, and ours' all-regime overhead."""
    rows, case = [], None
    ours_in = {}  # a case section's provenance line names the prediction ours planned in
    for line in lines:
        if line.startswith("## ") and line.endswith("(city · m/s · direction)"):
            case = line[3:].split(" (")[0]
            rows.append([case, {}])
        elif case and "ours planned in each mission's corridor prediction" in line:
            ours_in[case] = "corridor"
        elif case and line.startswith("| ") and rows and line.split(" | ")[0][2:] in REGIMES:
            cells = [c.strip() for c in line.strip("|").split("|")]
            if len(cells) == 4 and (cells[1].startswith(("yes", "no", "–"))):
                rows[-1][1][cells[0]] = cells
    rows = [r for r in rows if r[1]]
    if not rows:
        return []
    out = ["## Overview", "",
           "Per evaluated case: ours < profile < agnostic (yes/no) and ours' share of the "
           "ground-truth saving, per regime; ours' overhead vs ground truth over all regimes; "
           "the prediction ours planned in (each mission's corridor prediction, as `plan` "
           "makes it, or one full-field prediction).",
           "", "| case | all | tail | head | cross | ours' overhead (all) | ours planned in |",
           "|---|---|---|---|---|---:|---|"]
    for case, v in rows:
        cell = lambda g: (f"{v[g][1].split(' ')[0]}, {v[g][2].split(' ')[0]}" if g in v else "–")
        over = v["all"][3] if "all" in v else "–"
        out.append(f"| {case} | " + " | ".join(cell(g) for g in REGIMES)
                   + f" | {over} | {ours_in.get(case, 'full field')} |")
    return out + [""]


def inference_time(d: Path, r: str):
    """(seconds, patches) of ours' prediction at corridor width r from an eval folder's
    prediction.json: the full field for r = full, else the mean of its timed corridor
    missions; None when absent."""
    p = d / "prediction.json"
    if not p.is_file():
        return None
    doc = json.loads(p.read_text())
    if r == "full":
        f = doc.get("full") or {}
        return (f["seconds"], f["patches"]) if "seconds" in f else None
    c = doc.get("corridor") or {}
    return (c["mean_s"], c["mean_patches"]) if "mean_s" in c else None


def fmt(v, nd=2):
    try:
        return f"{float(v):.{nd}f}"
    except (TypeError, ValueError):
        return "–"


def machine():
    model = "unknown"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = "?"
    try:
        for line in open("/proc/meminfo"):
            if line.startswith("MemTotal"):
                mem = f"{int(line.split()[1]) / 2**20:.1f} GiB"
    except OSError:
        pass
    import os
    return f"{model}, {os.cpu_count()} logical CPUs, {mem} RAM, {platform.platform()}"


def run(cmd):
    try:
        return subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip()
    except Exception:
        return "unknown"


def previous_sections(report: Path):
    """The previous REPORT.md's sections by heading ("## ..."), and its runtime log lines, so a
    case evaluated on another machine (whose results/ folder is not here) keeps its tables."""
    if not report.is_file():
        return {}, []
    sections, name = {}, None
    for line in report.read_text().splitlines():
        # Case sections hold summary.md's own "## " tables: only these headings start one.
        if line.startswith("## ") and (line.endswith("(city · m/s · direction)")
                                       or line.startswith(("## Runtimes", "## Corridor study"))):
            name = line
            sections[name] = []
        elif name is not None:
            sections[name].append(line)
    log = []
    for line in sections.get("## Runtimes (UTC start/end of each step)", []):
        if line and line != "```":
            log.append(line)
    return sections, log


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--cases", required=True)
    ap.add_argument("--corridor-case", default="")
    a = ap.parse_args()
    lines = ["# geowind benchmark suite report", ""]
    old, old_log = previous_sections(a.out / "REPORT.md")
    heading = lambda case: f"## {case.replace('_', ' · ')} (city · m/s · direction)"
    carried = [c for c in a.cases.split() if read_summary(a.out / "eval" / c) is None
               and old.get(heading(c), ["not run yet"]) and
               "not run yet" not in "\n".join(old.get(heading(c), ["not run yet"]))]
    done = [c for c in a.cases.split() if read_summary(a.out / "eval" / c) is not None] + carried
    lines += [f"- cases evaluated: {len(done)} of {len(a.cases.split())} ({', '.join(done) or 'none'});"
              " the others say \"not run yet\" below",
              f"- machine: {machine()}",
              f"- geowind: {run(['target/release/geowind', '--version'])}; report written at commit "
              f"{run(['git', 'rev-parse', '--short', 'HEAD'])} (cases may have run with "
              "earlier builds)",
              f"- generated by `scripts/suite.sh`; per-case tables below come from each "
              f"eval folder's summary.md",
              "- planner: warm starts spread over the flight band since commit da84f47 (21 Dec "
              "2026, 22:15 UTC); evaluations started before then flew R copies of the RRT's "
              "straight line (docs/planner.md)",
              "- planner: those spread warm starts are optimized in an altitude tube of ±15 m "
              "around themselves since commit b9a5e13 (23 Dec 2026); before, in the whole band "
              "(docs/planner.md, \"Altitude tubes\")",
              "- planner: a trajectory that cuts a roof edge between clearance samples is "
              "re-solved with denser samples instead of dropped since commit 42915a8 (24 Dec "
              "2026, 19:50 UTC; docs/planner.md, \"Clearance refinement\")",
              "- ours: `geowind eval` plans ours in each mission's own corridor prediction, "
              "as `geowind plan` predicts at mission time, since 25 Dec 2026 (`--ours-wind "
              "corridor`, the default). Evaluations begun before then planned it in one "
              "full-field prediction (`--ours-wind full`), whose patch lattice differs from a "
              "corridor's; such a folder is continued that way, or has its ours rows planned "
              "again in corridor predictions with `--replan ours` (`REPLAN_OURS=1`), its other "
              "methods' rows kept. Each case's provenance line says which, and every case "
              "carried over from an earlier report is a full-field one (docs/eval.md, "
              "\"Methods\")",
              "- ours: a corridor prediction continues the flight band's top 8 layers "
              "(111–123 m) from the layer below instead of running a third level of patches "
              "since commit 3d7a060 (25 Dec 2026, evening); that evening every corridor case "
              "then in the report had its ours rows planned again this way (`--replan ours`; "
              "its provenance line gives the time; docs/predict.md, \"Top layers\")",
              "- model: data/models/default is the fetch-aware model since commit 5e1c11a (24 "
              "Dec 2026, afternoon); cases evaluated before then used the base model, now "
              "data/models/base (docs/accuracy.md)",
              "- cities hs, hi, hx, hm, hd: held-out 480 m cities the suite synthesizes "
              "(`geowind city synth --size 480`, seeds 4001-4005, used by neither the training "
              "set nor the sample cities)",
              "- cities rotterdam, brussels, berlin: real districts (Rotterdam Delfshaven LoD2, "
              "Brussels Place Saint-Jean and Berlin Prenzlauer Berg OSM footprints) the suite "
              "imports from the shared real-city files (`geowind city import --cell 4`, "
              "docs/import.md); the training set holds synthetic cities only", ""]
    header_end = len(lines)
    log = a.out / "logs" / "suite.log"
    new_log = log.read_text().strip().splitlines() if log.is_file() else []
    runtimes = [x for x in old_log if x not in new_log] + new_log
    if runtimes:
        lines += ["## Runtimes (UTC start/end of each step)", "", "```", *runtimes[-80:], "```",
                  ""]
    for case in a.cases.split():
        d = a.out / "eval" / case
        s = read_summary(d)
        lines += [heading(case), ""]
        if case in carried:
            body = old[heading(case)]
            note = (f"(Carried over from the previous REPORT.md: results/suite/eval/{case} is "
                    "not on the machine that wrote this one.)")
            while body and body[0] == "":
                body = body[1:]
            lines += ([note, ""] if note not in body else []) + body
            while lines and lines[-1] == "":
                lines.pop()
            lines.append("")
            continue
        if s is None:
            lines += ["not run yet", ""]
            continue
        # A held-out city synthesized by suite.sh: its sidecar says how it was made.
        side_city = a.out / "cities" / f"{case.split('_')[0]}.json"
        if side_city.is_file():
            c = json.loads(side_city.read_text())
            if c.get("generator") == "geowind city import":
                src = Path(c.get("source_file", "?")).name
                lines += [f"Real district, held out (no real city is in the training set): "
                          f"`geowind city import {src} --cell 4`, "
                          f"{c.get('buildings', c.get('footprints', '?'))} buildings "
                          "(../shared/data/README.md gives source and licence; "
                          "docs/import.md).", ""]
            else:
                lines += [f"Held-out {c['size'][0]:g} m × {c['size'][1]:g} m city: `geowind city "
                          f"synth --style {c['style']} --size {c['size'][0]:g} --seed "
                          f"{c['seed']}`.", ""]
        side = read_cfd_side(a.out / "cfd" / f"{case}.json")
        if side:
            lines += [side, ""]
        if provenance(d):
            lines += [provenance(d), ""]
        methods = sorted({m for (_, m) in s}, key=["gt", "ours", "profile", "agnostic"].index)
        head = "| method | " + " | ".join(REGIMES) + " |"
        if case in PAPER:
            head += " paper (all / tail / head / cross) |"
        lines += ["Wh/km (mean ± std) and overhead vs ground truth:", "", head,
                  "|---|" + "---:|" * (len(REGIMES) + (1 if case in PAPER else 0))]
        for m in methods:
            cells = []
            for g in REGIMES:
                r = s.get((g, m))
                if r is None:
                    cells.append("–")
                    continue
                o = r["overhead_vs_gt_pct"]
                cells.append(f"{fmt(r['wh_per_km_mean'])} ± {fmt(r['wh_per_km_std'])}"
                             + (f" ({fmt(o, 1)} %)" if o and m != "gt" else ""))
            row = f"| {m} | " + " | ".join(cells) + " |"
            if case in PAPER:
                p = PAPER[case].get(m)
                row += (" " + " / ".join(f"{v:.1f}" for v in p) + " |") if p else " – |"
            lines.append(row)
        lines += ["", *verdicts(s, case), "", (d / "summary.md").read_text().split("\n", 2)[2], ""]
    corridor_heading = f"## Corridor study ({a.corridor_case}, all regimes)"
    corridor_here = a.corridor_case and any(
        (a.out / "corridor" / f"{a.corridor_case}_r{r}" / "summary.md").is_file()
        for r in ["full", "0.5", "0.2", "0.1"])
    if a.corridor_case and not corridor_here and corridor_heading in old:
        note = ("(Carried over from the previous REPORT.md: results/suite/corridor is not on the "
                "machine that wrote this one.)")
        body = old[corridor_heading]
        while body and body[0] == "":
            body = body[1:]
        lines += [corridor_heading, ""] + ([note, ""] if note not in body else []) + body
    elif a.corridor_case:
        lines += [f"## Corridor study ({a.corridor_case}, all regimes)", "",
                  "| method | corridor | missions | Wh/km | failures | paper Wh/km |",
                  "|---|---|---:|---:|---:|---:|"]
        times = []
        starts = [provenance(a.out / "corridor" / f"{a.corridor_case}_r{r}")
                  for r in ["full", "0.5", "0.2", "0.1"]]
        for r in ["full", "0.5", "0.2", "0.1"]:
            s = read_summary(a.out / "corridor" / f"{a.corridor_case}_r{r}")
            t = inference_time(a.out / "corridor" / f"{a.corridor_case}_r{r}", r)
            if t:
                times.append(f"| {r} | {t[0]:.2f} | {t[1]:.0f} |")
            if s is None:
                lines.append(f"| – | {r} | – | not run | – | – |")
                continue
            for (g, m), row in sorted(s.items()):
                if g != "all":
                    continue
                p = PAPER_CORRIDOR.get((m, r))
                lines.append(f"| {m} | {r} | {row['missions']} | {fmt(row['wh_per_km_mean'])} ± "
                             f"{fmt(row['wh_per_km_std'])} | {row['failures']} | "
                             f"{fmt(p, 1) if p else '–'} |")
        lines.append("")
        lines += [f"- r = {r}: {p}" for r, p in zip(["full", "0.5", "0.2", "0.1"], starts) if p]
        lines.append("")
        if times:
            lines += ["Inference time of ours per width (`prediction.json`: the full field once, "
                      "the corridor prediction of the first five missions, mean; wall s on the "
                      "eval's threads):", "", "| corridor | s | patches |", "|---|---:|---:|",
                      *times, ""]
    lines[header_end:header_end] = overview(lines)
    (a.out / "REPORT.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {a.out / 'REPORT.md'}")


def provenance(d: Path):
    """When the eval in folder d started or was last replanned (its run.json, which `--replan`
    rewrites) and, where run.json records them (since 21 Dec 2026), whether its warm starts
    were spread over the flight band (docs/planner.md)."""
    rj = d / "run.json"
    if not rj.is_file():
        return ""
    when = datetime.datetime.fromtimestamp(rj.stat().st_mtime, datetime.timezone.utc)
    text = f"Evaluation started (or last replanned) {when:%Y-%m-%d %H:%M} UTC"
    ident = json.loads(rj.read_text())
    ours = (ident.get("spec") or {}).get("ours_wind", "full")
    text += ("; ours planned in each mission's corridor prediction" if ours == "corridor"
             else "; ours planned in one full-field prediction")
    planner = ident.get("planner")
    if planner is None:
        text += " (planner settings not recorded in its run.json)"
    else:
        spread = "spread_altitudes: true" in planner
        text += "; warm starts " + ("spread over the flight band" if spread
                                    else "all from the RRT path")
        tube = re.search(r"cruise_tube_m: ([0-9.]+)", planner)
        if spread:
            text += (f", optimized in ±{float(tube.group(1)):g} m altitude tubes"
                     if tube and float(tube.group(1)) > 0 else ", optimized in the whole band")
        refine = re.search(r"clearance_refinements: ([0-9]+)", planner)
        text += (f"; clearance refinement up to {refine.group(1)} rounds"
                 if refine and int(refine.group(1)) > 0
                 else "; no clearance refinement (trajectories cutting a roof edge dropped)")
    return text + "."


def read_cfd_side(p: Path):
    if not p.is_file():
        return ""
    try:
        c = json.loads(p.read_text())["cfd"]
        pre = c.get("precursor")
        # Runs since 25 Dec 2026 spin up on a coarse twin grid first (docs/cfd.md).
        start = (f"after a {pre['time_s']:.0f} s coarse precursor ({pre['wall_s']:.0f} s wall), "
                 if pre else "without a precursor, ")
        return (f"CFD: {c['domain']['dims_xyz']} cells, {start}{c['simulated']['steps']} steps, "
                f"averaged {c['simulated']['averaged_s']:.0f} s, final mean change "
                f"{100 * c['convergence']['mean_change_final']:.2f} %, wall "
                f"{c['performance']['wall_s_this_session']:.0f} s (last session).")
    except (KeyError, ValueError, TypeError):
        return ""


if __name__ == "__main__":
    main()
