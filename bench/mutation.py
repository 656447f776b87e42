"""Mutation testing (mutmut 3) of the modules that carry the product's claims.

``make mutation`` (``python -m bench.mutation [NAME ...]``) runs each module of
:data:`TARGETS` on its own, against a fast, targeted test selection, and writes the score
and every surviving mutant (with its diff) to ``bench/results/mutation.json``. It is not
part of ``make test``.

mutmut imports the mutated package from ``mutants/src``; dpflex lives in ``backend/``, so
each module gets a work folder ``.mutation/NAME/`` with ``src -> ../../backend``,
``tests -> ../../tests`` and a ``pyproject.toml`` of its own ([tool.mutmut] for that
module and the repository's pytest options). Workers fork from a fork server that has only
collected the tests, so no cache (``lru_cache`` of the Gaussian sigma, the OpenDP
measurements, the sequences) is filled by unmutated code before a mutant runs.

To add a module: one :class:`Target` in :data:`TARGETS` (its source below ``backend/``, the
tests that state its claims, and any environment those tests need).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
WORK = REPO / ".mutation"
RESULTS = REPO / "bench" / "results" / "mutation.json"
FAST_STATISTICS = {"DPFLEX_FAST_STATISTICS": "1"}  # see tests/core/test_privacy_statistics.py

TEXT_LINE = r'^\s*[rbfu]*".*"[\s,)]*$'
"""Lines that begin with a string literal (the continuation lines of error messages and of
the accounting's explanation) are not mutated: their mutants change wording only."""

CORE = "tests/core/"
SOLVER_TESTS = (  # bound, gap, status vs brute force; the step budget; SCIP's record; soft band
    CORE + "test_solver_claims.py",
    CORE + "test_bounds.py",
    CORE + "test_controllers.py",
    CORE + "test_step_budget.py",
    CORE + "test_scip_record.py",
    CORE + "test_cold_drift.py",
)

FORECAST_TESTS = (CORE + "test_forecasters.py", CORE + "test_forecasters_clearsky.py",
                  CORE + "test_forecasters_uploaded.py", CORE + "test_forecasters_ml.py",
                  CORE + "test_forecast_skill.py", CORE + "test_forecast_causality.py")
ACCESS_TESTS = (  # SQLite only: the PostgreSQL + Redis variants repeat the same claims
    "tests/api/test_credential_rules.py", "tests/api/test_auth_api.py",
    "tests/api/test_accounts_api.py", "-knot postgres")
#: mutmut runs the tests in mutants/, where dpflex finds no migrations/ of its own
MIGRATIONS = {"DPFLEX_MIGRATIONS_DIR": str(REPO / "migrations")}


@dataclass(frozen=True)
class Target:
    """One module under mutation.

    source : path below ``backend/`` of the file to mutate
    tests : pytest arguments selecting the tests that state its claims (files, ``-k``...)
    env : environment of the test runs (e.g. smaller statistical samples)
    """

    source: str
    tests: tuple[str, ...]
    env: dict[str, str] = field(default_factory=dict)


TARGETS: dict[str, Target] = {
    "privacy": Target("dpflex/core/privacy.py",
                      (CORE + "test_privacy.py", CORE + "test_privacy_release.py",
                       CORE + "test_privacy_statistics.py", CORE + "test_privacy_accounting.py",
                       CORE + "test_privacy_protection.py", CORE + "test_privacy_sigma.py"),
                      FAST_STATISTICS),
    "mpc": Target("dpflex/core/mpc.py", SOLVER_TESTS),
    "choice_problem": Target("dpflex/core/choice_problem.py", SOLVER_TESTS),
    "lagrangian": Target("dpflex/core/lagrangian.py", SOLVER_TESTS),
    # only the tests that run SCIP (a survivor runs every covering test: 5 s, not 12 s)
    "scip_choice": Target("dpflex/core/scip_choice.py", (*SOLVER_TESTS, "-kscip")),
    "sequences": Target("dpflex/core/sequences.py", (CORE + "test_sequences.py", *SOLVER_TESTS)),
    "envelope": Target("dpflex/core/envelope.py",
                       (CORE + "test_envelope.py", CORE + "test_controllers.py",
                        CORE + "test_solver_claims.py",
                        CORE + "test_closed_loop.py")),
    "thermal": Target("dpflex/core/thermal.py",
                      (CORE + "test_thermal.py", CORE + "test_solver_claims.py")),
    # forecasts: causality (no data after t_k), skill, the uploaded rows and their validation
    "baselines": Target("dpflex/core/forecast/baselines.py", FORECAST_TESTS),
    "clearsky": Target("dpflex/core/forecast/clearsky.py", FORECAST_TESTS),
    "skill": Target("dpflex/core/forecast/skill.py", FORECAST_TESTS),
    "uploaded": Target("dpflex/core/forecast/uploaded.py", FORECAST_TESTS),
    "forecast_csv": Target("dpflex/io/forecast_csv.py", ("tests/io/test_forecast_csv.py",)),
    "ml": Target("dpflex/core/forecast/ml.py", FORECAST_TESTS),
    # access: scope capped by role, key expiry and revocation, token hashing and comparison
    "principal": Target("dpflex/api/auth/principal.py", ACCESS_TESTS, MIGRATIONS),
    "secrets": Target("dpflex/services/credentials.py", ACCESS_TESTS, MIGRATIONS),
    "accounts": Target("dpflex/services/accounts.py", ACCESS_TESTS, MIGRATIONS),
    "dependencies": Target("dpflex/api/auth/dependencies.py", ACCESS_TESTS, MIGRATIONS),
}
"""The modules whose claims are stated (privacy scale, guarantee and accounting; the
solver's bound, gap and status; the envelope's bounds; the zero-order-hold physics)."""


def _toml_value(value: object) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return json.dumps(value)  # strings and numbers: JSON's spelling is TOML's


def work_folder(name: str, target: Target, root: Path = WORK,
                timeout_multiplier: float = 10.0) -> Path:
    """A fresh ``ROOT/NAME`` laid out the way mutmut expects (see module docstring)."""
    folder = root / name
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    (folder / "src").symlink_to(REPO / "backend", target_is_directory=True)
    (folder / "tests").symlink_to(REPO / "tests", target_is_directory=True)
    pytest_options = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["pytest"][
        "ini_options"]
    mutmut = {
        "source_paths": ["src/dpflex"],
        "only_mutate": [f"src/{target.source}"],
        "pytest_add_cli_args_test_selection": list(target.tests),
        "process_isolation": "forkserver",
        "use_git_change_detection": False,
        # a mutant's tests get (estimate + 30 s) x 10 of wall time: on a shared machine a
        # niced run gets little CPU, and mutmut's default (x 15 / 2 over 1 s) times out
        # mutants that the tests do kill (a forked worker also recomputes what the stats
        # run had cached, e.g. the Gaussian sigma)
        "timeout_constant": 30.0,
        "timeout_multiplier": timeout_multiplier,
        "do_not_mutate_patterns": [TEXT_LINE],
    }
    lines = ["[tool.mutmut]"] + [f"{k} = {_toml_value(v)}" for k, v in mutmut.items()]
    lines += ["", "[tool.pytest.ini_options]"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in pytest_options.items()]
    (folder / "pyproject.toml").write_text("\n".join(lines) + "\n")
    return folder


def _mutmut(folder: Path, *args: str, env: dict[str, str] | None = None,
            log: Path | None = None) -> str:
    command = [str(Path(sys.executable).with_name("mutmut")), *args]
    full_env = {**os.environ, **(env or {})}
    if log is None:
        done = subprocess.run(command, cwd=folder, env=full_env, check=True,
                              capture_output=True, text=True)
        return done.stdout
    with log.open("w") as out:
        subprocess.run(command, cwd=folder, env=full_env, check=True, stdout=out,
                       stderr=subprocess.STDOUT)
    return ""


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_target(name: str, target: Target, max_children: int,
               only: tuple[str, ...] = (), timeout_multiplier: float = 10.0) -> dict[str, object]:
    """Mutate one module; its counts, score [%], CPU and wall time [s] and survivors.

    ``only``: mutmut's own mutant-name patterns (e.g. ``dpflex.core.privacy.x_gaussian*``);
    the other mutants of the module count as ``not_checked`` and out of the score."""
    folder = work_folder(name, target, timeout_multiplier=timeout_multiplier)
    cpu0, wall0 = _children_cpu_s(), time.perf_counter()
    _mutmut(folder, "run", "--max-children", str(max_children), *only, env=target.env,
            log=folder / "run.log")
    cpu_s, wall_s = _children_cpu_s() - cpu0, time.perf_counter() - wall0
    _mutmut(folder, "export-cicd-stats")
    counts = json.loads((folder / "mutants" / "mutmut-cicd-stats.json").read_text())
    listing = _mutmut(folder, "results")
    survivors = []
    for line in listing.splitlines():
        match = re.match(r"\s*(\S+): (survived|no tests|timeout|suspicious)", line)
        if match:
            diff = _mutmut(folder, "show", match.group(1))
            survivors.append({"mutant": match.group(1), "status": match.group(2),
                              "diff": diff.strip()})
    checked = sum(v for k, v in counts.items() if k not in ("total", "skipped"))
    counts["not_checked"] = counts["total"] - counts["skipped"] - checked
    tested = checked
    return {
        "only": list(only),
        "timeout_multiplier": timeout_multiplier,
        "source": f"backend/{target.source}",
        "tests": list(target.tests),
        "env": target.env,
        "counts": counts,
        "score_percent": round(100.0 * counts["killed"] / tested, 1) if tested else None,
        "cpu_s": round(cpu_s, 1),
        "wall_s": round(wall_s, 1),
        "survivors": survivors,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.mutation", description=__doc__)
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"modules to mutate (default: all of {', '.join(TARGETS)})")
    parser.add_argument("--max-children", type=int, default=2,
                        help="mutants tested at once (default 2; make mutation runs niced)")
    parser.add_argument("--only", action="append", default=[], metavar="PATTERN",
                        help="mutmut mutant names or globs to run (repeatable); the rest of "
                        "the module is reported as not checked")
    parser.add_argument("--timeout-multiplier", type=float, default=10.0, metavar="X",
                        help="a mutant's wall time limit is (estimate + 30 s) x X (default 10); "
                        "lower it for mutants that hang (a broken Gaussian sigma search)")
    args = parser.parse_args(argv)
    names = args.names or list(TARGETS)
    unknown = [n for n in names if n not in TARGETS]
    if unknown:
        parser.error(f"unknown module(s) {', '.join(unknown)}; known: {', '.join(TARGETS)}")
    for name in names:
        print(f"mutation: {name} ({TARGETS[name].source}) ...", flush=True)
        r = run_target(name, TARGETS[name], args.max_children, tuple(args.only),
                       args.timeout_multiplier)
        print(f"mutation: {name}: {r['counts']['killed']} of {r['counts']['total']} killed "
              f"({r['score_percent']} %), {len(r['survivors'])} left, {r['cpu_s']} s CPU",
              flush=True)
        # read again just before writing: other modules may be running alongside
        results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
        results[name] = r
        RESULTS.write_text(json.dumps(results, indent=2, ensure_ascii=False) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
