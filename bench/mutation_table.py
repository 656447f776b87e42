"""The mutation score table, ``bench/results/mutation.md``, written from
``bench/results/mutation.json``.

``python -m bench.mutation_table`` writes the table; ``--check`` exits 1 when the file on
disk differs from what the JSON gives; ``--command KEY`` prints the command that runs the
mutants of one row again.

Each entry of the JSON is one run of ``python -m bench.mutation`` (its mutmut counts and
every surviving mutant's diff) and, once its survivors were reviewed, an ``outcome``:
how many mutants are killed after the tests written for the survivors (each kill checked
by applying the mutant by hand, watching the test fail and restoring it), how many of the
rest are equivalent, how many are left for another reason, and why. A run of
``bench.mutation`` replaces its module's entry, outcome included; the table then shows
mutmut's own counts until the survivors are reviewed again.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
RESULTS_JSON = REPO / "bench" / "results" / "mutation.json"
RESULTS_MD = REPO / "bench" / "results" / "mutation.md"

#: Statuses of mutmut that mean the tests detected the mutant (a SCIP crash kills the
#: test process: detected, and counted so in the outcome).
DETECTED = ("killed", "segfault")
UNDETECTED = ("survived", "no_tests", "timeout", "suspicious")


@dataclass(frozen=True)
class Row:
    """One run of the table.

    checked: mutants whose tests ran (by mutmut, or applied by hand); mutmut_killed /
    mutmut_left: mutmut's verdicts (None: checked by hand only); killed: detected after
    the review; equivalent: behave exactly as the original (None: not counted apart);
    other: left for another reason (heuristic quality, work accounting, a hang);
    removed: mutants of code deleted since.
    """

    key: str
    group: str
    checked: int
    mutmut_killed: int | None
    mutmut_left: int | None
    killed: int | None
    equivalent: int | None
    other: int | None
    removed: int
    why: str
    command: str


def _mutmut_counts(entry: dict[str, Any]) -> tuple[int, int, int] | None:
    """(checked, detected, undetected) by mutmut, or None for a run checked by hand."""
    counts = entry.get("counts")
    if counts is None:
        return None
    detected = sum(int(counts.get(k, 0)) for k in DETECTED)
    undetected = sum(int(counts.get(k, 0)) for k in UNDETECTED)
    return detected + undetected, detected, undetected


def command(key: str, entry: dict[str, Any]) -> str:
    """The command that runs this row's mutants again (the results land under the
    module's name in mutation.json)."""
    module = key.split(".")[0]
    only = [p if p.startswith("dpflex.") else f"{_prefix(entry)}{p}"
            for p in entry.get("only", [])]
    if not only:
        return f"make mutation MODULES={module}"
    parts = [".venv/bin/python", "-m", "bench.mutation", module]
    for pattern in only:
        parts += ["--only", pattern]
    if entry.get("timeout_multiplier", 10.0) != 10.0:
        parts += ["--timeout-multiplier", f"{entry['timeout_multiplier']:g}"]
    return shlex.join(parts)


def _prefix(entry: dict[str, Any]) -> str:
    """``dpflex.core.forecast.ml.`` for ``backend/dpflex/core/forecast/ml.py``."""
    source = str(entry["source"]).removeprefix("backend/").removesuffix(".py")
    return source.replace("/", ".") + "."


def rows(results: dict[str, Any]) -> list[Row]:
    """One row per run, by module and then run; raises ValueError when an outcome's parts do
    not add up to the mutants checked."""
    out = []
    for key, entry in sorted(results.items(), key=lambda kv: (kv[1]["source"], kv[0])):
        outcome = entry.get("outcome") or {}
        by_mutmut = _mutmut_counts(entry)
        checked = int(outcome.get("checked") or (by_mutmut[0] if by_mutmut else entry["checked"]))
        killed = outcome.get("killed_after_review")
        equivalent = outcome.get("equivalent")
        other = outcome.get("left_other")
        removed = int(outcome.get("removed", 0))
        if killed is not None:
            total = killed + (equivalent or 0) + (other or 0) + removed
            if total != checked:
                raise ValueError(f"{key}: killed {killed} + equivalent {equivalent} + other "
                                 f"{other} + removed {removed} != {checked} checked")
        out.append(Row(
            key=key, group=str(outcome.get("group", key)), checked=checked,
            mutmut_killed=by_mutmut[1] if by_mutmut else None,
            mutmut_left=by_mutmut[2] if by_mutmut else None,
            killed=killed, equivalent=equivalent, other=other, removed=removed,
            why=str(outcome.get("why_left", "")), command=command(key, entry)))
    return out


def _n(value: int | None) -> str:
    return "–" if value is None else f"{value:,}"


def _score(killed: int | None, checked: int) -> str:
    return "–" if killed is None or not checked else f"{100.0 * killed / checked:.1f} %"


def _left(row: Row) -> str:
    if row.killed is None:
        return "not reviewed"
    parts = []
    if row.equivalent:
        parts.append(f"{row.equivalent} equivalent")
    if row.other:
        parts.append(f"{row.other} " + ("left" if row.equivalent is not None
                                        else "equivalent or not a claim"))
    if row.removed:
        parts.append(f"{row.removed} removed with their code")
    text = ", ".join(parts) or "none"
    return f"{text}: {row.why}" if row.why not in ("", "equivalent") else text


def table(results: dict[str, Any]) -> str:
    """The Markdown text of mutation.md."""
    all_rows = rows(results)
    lines = [
        "# Mutation scores",
        "",
        "Written by `python -m bench.mutation_table` from `bench/results/mutation.json`;",
        "do not edit by hand. Each row is one run of `python -m bench.mutation` (mutmut 3)",
        "over the functions of a module that carry the product's claims, against that",
        "module's own fast test selection (`bench.mutation.TARGETS`).",
        "",
        "- **checked**: mutants whose tests ran (by mutmut, or applied by hand where",
        "  mutmut's counts are –);",
        "- **mutmut**: killed (a SCIP crash under the mutant counts as killed) and left",
        "  (survived, no tests, timeout) in that run;",
        "- **after review**: killed once tests were written for the survivors, each kill",
        "  checked by applying the mutant by hand, watching the test fail and restoring it;",
        "- **score**: after review / checked;",
        "- **left**: what the tests cannot or need not detect, and why (equivalent: the",
        "  mutant behaves exactly as the original).",
        "",
        "Every surviving mutant's diff is in `mutation.json` (`survivors`).",
        "`.venv/bin/python -m bench.mutation_table --command RUN` prints the command that runs",
        "the mutants of a row again (their results land under the module's name in",
        "mutation.json, replacing its entry until its survivors are reviewed again).",
        "",
        "| run | module: functions | checked | mutmut killed / left | after review | score "
        "| left, and why | run again |",
        "|---|---|---:|---:|---:|---:|---|---|",
    ]
    for r in all_rows:
        mutmut = ("by hand" if r.mutmut_killed is None
                  else f"{_n(r.mutmut_killed)} / {_n(r.mutmut_left)}")
        run = f"`{r.command}`" if len(r.command) <= 60 else "`--command RUN`"
        lines.append(f"| `{r.key}` | {r.group} | {_n(r.checked)} | {mutmut} | {_n(r.killed)} | "
                     f"{_score(r.killed, r.checked)} | {_left(r)} | {run} |")
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.mutation_table",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true",
                        help="exit 1 when mutation.md differs from what mutation.json gives")
    parser.add_argument("--command", metavar="KEY",
                        help="print the command that runs the mutants of one row again")
    args = parser.parse_args(argv)
    results = json.loads(RESULTS_JSON.read_text(encoding="utf-8"))
    if args.command:
        if args.command not in results:
            parser.error(f"no run {args.command!r}; known: {', '.join(results)}")
        print(command(args.command, results[args.command]))
        return 0
    text = table(results)
    if args.check:
        same = RESULTS_MD.is_file() and RESULTS_MD.read_text(encoding="utf-8") == text
        if not same:
            print(f"{RESULTS_MD} is not what {RESULTS_JSON.name} gives; run "
                  "python -m bench.mutation_table", file=sys.stderr)
        return 0 if same else 1
    RESULTS_MD.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
