"""Issue 12 acceptance suites at full size, with progress lines and the figures for
bench/RESULTS.md and docs/perception.md.

    python bench/acceptance_perception.py                      # every suite, full sizes
    python bench/acceptance_perception.py --suite mixed        # one suite
    python bench/acceptance_perception.py --suite mixed --seed 3000017   # reproduce one case
    python bench/acceptance_perception.py --subset             # the make-test subset

The suites, their cases and the judge live in tests/acceptance_scenes.py and
tests/acceptance_judge.py (shared with tests/test_acceptance_perception.py).
Exit status 1 when any bound of issue 12 is not met.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import acceptance_scenes as acc  # noqa: E402


def bounds_met(suite: str, s: dict) -> list:
    """The issue-12 bounds not met by the suite's figures (empty = all met)."""
    missed = []
    if s["failed_cases"]:
        missed.append(f"{s['failed_cases']} of {s['cases']} cases failed (bound: none)")
    if suite == "empty" and s["sets"] != s["cases"] * acc.EMPTY_SETS_PER_CASE:
        missed.append(f"{s['sets']} sets judged of {s['cases'] * acc.EMPTY_SETS_PER_CASE}")
    if suite == "detection" and not (
        s["placements"] == s["cases"] * acc.PLACEMENTS_PER_CASE and s["held"] == s["placements"]
    ):
        missed.append(
            f"held {s['held']}/{s['placements']} placements of {s['cases'] * acc.PLACEMENTS_PER_CASE} (bound: 100 %)"
        )
    if suite == "empty" and s["holds"] != 0:
        missed.append(f"{s['holds']} holds in {s['sets']} empty sets (bound: 0)")
    if suite == "mixed":
        if s["conservative_ok"] != s["scenes"]:
            missed.append(f"conservative in {s['conservative_ok']}/{s['scenes']} scenes (bound: 100 %)")
        if s["boxes_ok"] != s["scenes"]:
            missed.append(f"boxes contain their obstacle in {s['boxes_ok']}/{s['scenes']} scenes (bound: 100 %)")
        if s["precise_accepted"] < 0.8 * max(1, s["precise_eligible"]):
            missed.append(f"precise box accepted {s['precise_accepted']}/{s['precise_eligible']} (bound: 80 %)")
    if suite == "uncertainty" and s["within"] < 0.99 * max(1, s["scored"]):
        missed.append(f"within 3 x uncertainty {s['within']}/{s['scored']} (bound: 99 %)")
    return missed


def _f(value, digits=1):
    return "n/a" if value is None or value != value else f"{value:.{digits}f}"


def markdown(report: dict) -> str:
    """The figures as the table of bench/RESULTS.md and docs/perception.md."""
    rows = ["| suite | bound (issue 12) | measured |", "|---|---|---|"]
    for suite, s in report.items():
        if suite == "detection":
            per = ", ".join(f"{k[5:]} {v}" for k, v in s.items() if k.startswith("held "))
            rows.append(
                f"| detection capability | held in 100 % of >= 1,000 placements | {s['held']}/{s['placements']} held ({per}) |"
            )
        elif suite == "empty":
            rows.append(f"| empty cell | no hold in >= 1,000 sets | {s['holds']} holds in {s['sets']} sets |")
        elif suite == "mixed":
            rows.append(
                f"| conservative occupancy | 100 % of >= 500 scenes (>= 100 non-box) | {s['conservative_ok']}/{s['scenes']} "
                f"scenes ({s['non_box_scenes']} non-box); over-estimate occupied/true volume median "
                f"{_f(s['overestimate_median'])}, p95 {_f(s['overestimate_p95'])} |"
            )
            rows.append(f"| never a wrong box | 0 violations | {s['scenes'] - s['boxes_ok']} scenes with a violation |")
            rows.append(
                f"| precise box accepted (plain/taped boxes, shadows) | >= 80 % | {s['precise_accepted']}/"
                f"{s['precise_eligible']}; top-corner error median {_f(s['precise_corner_err_median_mm'])} mm, "
                f"p95 {_f(s['precise_corner_err_p95_mm'])} mm, max {_f(s['precise_corner_err_max_mm'])} mm |"
            )
        elif suite == "uncertainty":
            rows.append(
                f"| uncertainty (poses off 2 mm / 0.1 deg) | true corner within 3 x uncertainty_mm in >= 99 % | "
                f"{s['within']}/{s['scored']} scored scenes (precise box in {s['scored']} of {s['scenes']}); "
                f"error/uncertainty median {_f(s['ratio_median'], 2)}, p99 {_f(s['ratio_p99'], 2)} |"
            )
    return "\n".join(rows)


def _run(job):
    return acc.run_case(*job)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--suite", choices=acc.SUITES, action="append", help="suite(s) to run (default: all)")
    ap.add_argument("--seed", type=int, help="run only this case (with --suite) and print everything about it")
    ap.add_argument("--subset", action="store_true", help="the make-test subset instead of the full sizes")
    ap.add_argument("--every", type=int, default=50, help="print a progress line every N cases")
    ap.add_argument("--json", type=Path, help="also write the figures to this file")
    ap.add_argument(
        "--jobs", type=int, default=1, help="cases run in this many processes (results do not depend on it)"
    )
    args = ap.parse_args(argv)
    suites = args.suite or list(acc.SUITES)
    if args.seed is not None:
        if len(suites) != 1:
            ap.error("--seed needs exactly one --suite")
        out = acc.run_case(suites[0], args.seed)
        print(f"{suites[0]} seed {args.seed}: {'FAILED' if out.failures else 'passed'}")
        for m in out.failures:
            print("  " + m)
        print("  figures: " + json.dumps(out.figures, default=str))
        return 1 if out.failures else 0
    report, missed_all = {}, []
    for suite in suites:
        seeds = acc.case_seeds(suite, full=not args.subset)
        print(f"== {suite}: {len(seeds)} cases (seeds {seeds[0]}..{seeds[-1]})", flush=True)
        t0 = time.perf_counter()
        outs = []
        pool = None
        if args.jobs > 1:
            import multiprocessing

            pool = multiprocessing.get_context("fork").Pool(args.jobs)
            results = pool.imap(_run, [(suite, seed) for seed in seeds])
        else:
            results = (acc.run_case(suite, seed) for seed in seeds)
        for k, out in enumerate(results, 1):
            outs.append(out)
            for m in outs[-1].failures:
                print("  FAIL " + m, flush=True)
            if k % args.every == 0 or k == len(seeds):
                bad = sum(bool(o.failures) for o in outs)
                print(f"  {suite} {k}/{len(seeds)} cases, {bad} failed, {time.perf_counter() - t0:.0f} s", flush=True)
        if pool is not None:
            pool.close()
        s = acc.summarise(suite, outs)
        s["seconds"] = round(time.perf_counter() - t0, 1)
        missed = bounds_met(suite, s)
        s["bounds_missed"] = missed
        missed_all += [f"{suite}: {m}" for m in missed]
        report[suite] = s
        print(f"== {suite} figures:")
        for key, value in s.items():
            print(f"  {key}: {round(value, 3) if isinstance(value, float) else value}")
    if args.json:
        args.json.write_text(json.dumps(report, indent=2, default=str))
    print("\n" + markdown(report))
    print("all issue-12 bounds met" if not missed_all else "bounds NOT met:\n  " + "\n  ".join(missed_all))
    return 1 if missed_all else 0


if __name__ == "__main__":
    sys.exit(main())
