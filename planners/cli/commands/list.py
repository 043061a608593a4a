"""``planners list``: the built-in scenarios."""

from __future__ import annotations

import argparse

NAME = "list"
HELP = "List the built-in planning scenarios (names usable with 'planners plan')."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-v", "--verbose", action="store_true",
                        help="also print each scenario's specification and description")


def run(args: argparse.Namespace) -> int:
    import sys

    from planners.errors import ScenarioError
    from planners.scenarios.scenario import builtin_scenarios
    from planners.scenarios.scenario import load_scenario
    from stljax.language.printing import to_string

    rows = []
    for name in builtin_scenarios():
        try:
            sc = load_scenario(name)
        except ScenarioError as exc:  # pragma: no cover - built-ins are tested
            print(f"planners {NAME}: {exc}", file=sys.stderr)
            return 2
        rows.append((sc, name))
    width = max(len(name) for _, name in rows)
    print(f"{'name':{width}}  {'T':>4}  {'dt':>4}  {'objective':9}  {'rho_min':>7}  regions")
    for sc, name in rows:
        opts = sc.options
        print(f"{name:{width}}  {sc.horizon:4d}  {sc.dt:4g}  {opts.objective:9}  "
              f"{opts.rho_min:7g}  {len(sc.regions)}")
        if args.verbose:
            print(f"{'':{width}}  spec: {to_string(sc.formula, sc.signals)}")
            print(f"{'':{width}}  {sc.description}")
    return 0
