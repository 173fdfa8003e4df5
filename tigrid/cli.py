"""The ``tigrid`` command line: parse, call the library, print.

One ``_cmd_<name>(args) -> int`` per subcommand, registered in :func:`build_parser`.
Exit codes: 0 success, 2 bad input (one line on stderr), 3 a valid scenario with an
infeasible object, 130 interrupted (``tigrid batch``: what finished is written).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from tigrid._version import __version__
from tigrid.check.conflicts import Conflict, nominal_conflicts
from tigrid.errors import PlanFileError, ScenarioError, WorkerError
from tigrid.files import check_output_dir, check_writable, write_atomic
from tigrid.model.geometry import desired_arrival, path_of
from tigrid.model.scenario import Objective, Regions, Scenario, Solver, load_scenario
from tigrid.model.settings import ProfileKind

if TYPE_CHECKING:
    import pandas as pd

EXIT_VIOLATION = 1
EXIT_BAD_INPUT = 2
EXIT_INFEASIBLE = 3
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as shells report it


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        # Outputs are written by rename: an interrupted run leaves nothing half written.
        print("tigrid: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # The reader (e.g. `| head`) went away: nothing is wrong with the input.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except (ScenarioError, PlanFileError, OSError, WorkerError) as exc:
        message = " ".join(str(exc).split())  # always one line
        print(f"tigrid: error: {message}", file=sys.stderr)
        # A worker that stopped is not the input's fault.
        return 1 if isinstance(exc, WorkerError) else EXIT_BAD_INPUT


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="tigrid", description="Speed planning among moving obstacles on space/time graphs.")
    parser.add_argument("--version", action="version", version=f"tigrid {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    check = sub.add_parser("check", help="validate a scenario and list its nominal conflicts")
    check.add_argument("scenario", help="scenario TOML file")
    check.add_argument("--json", action="store_true", help="print JSON instead of tables")
    check.set_defaults(func=_cmd_check)

    plan = sub.add_parser("plan", help="plan speed profiles and write the plan file")
    plan.add_argument("scenario", help="scenario TOML file")
    plan.add_argument("-o", "--output", default="plan.json",
                      help="plan file to write (default: plan.json)")
    plan.add_argument("--solver", choices=[s.value for s in Solver])
    plan.add_argument("--objective", choices=[o.value for o in Objective])
    plan.add_argument("--profile", choices=[k.value for k in ProfileKind],
                      help="speed profile: optimal (default, piecewise-jerk QP in the "
                           "corridor) or paper (the paper's tracker)")
    plan.add_argument("--regions", choices=[r.value for r in Regions])
    plan.add_argument("--ds", type=_positive_float, help="STG cell length (length units)")
    _add_param_option(plan)
    _add_runtime_options(plan)
    _add_processes_option(plan)
    plan.add_argument("--json", action="store_true", help="print the plan file to stdout too")
    plan.set_defaults(func=_cmd_plan)

    verify = sub.add_parser("verify", help="check a plan file in continuous time")
    verify.add_argument("scenario", help="scenario TOML file")
    verify.add_argument("plan", help="plan JSON file")
    verify.set_defaults(func=_cmd_verify)

    report = sub.add_parser("report", help="write a self-contained HTML report of a plan")
    report.add_argument("scenario", help="scenario TOML file")
    report.add_argument("-o", "--output", metavar="DIR",
                        help="directory for index.html (default: reports/<scenario name>/)")
    report.add_argument("--plan", metavar="FILE",
                        help="report this plan file (compared with a fresh plan) instead of "
                             "planning now")
    _add_param_option(report)
    _add_runtime_options(report)
    _add_processes_option(report, "; a fleet's figures are rendered in as many")
    report.set_defaults(func=_cmd_report)

    export = sub.add_parser("export", help="write a plan's samples as CSV or JSON rows")
    export.add_argument("plan", help="plan JSON file")
    export.add_argument("--format", choices=["csv", "json"], default="csv",
                        help="csv (default) or json: one row per sample per object")
    export.add_argument("-o", "--output", metavar="FILE",
                        help="file to write (atomically); default: standard output")
    export.set_defaults(func=_cmd_export)

    batch = sub.add_parser(
        "batch", help="plan many scenarios and parameter sweeps on a Dask cluster",
        description="Each (scenario, parameter combination) is one Dask task. Results go "
                    "to DIR: results.parquet/.csv (one row per task and controllable "
                    "object), summary.parquet/.csv, index.html; a rerun with the same -o "
                    "skips the tasks already finished.")
    batch.add_argument("inputs", nargs="*", metavar="SCENARIO|DIR",
                       help="scenario files, or directories of them (*.toml)")
    batch.add_argument("--generate", metavar="FAMILY",
                       help="also plan COUNT generated scenarios of this family (written to "
                            "DIR/scenarios/; see tigrid generate)")
    batch.add_argument("--count", type=_positive_int, default=10,
                       help="scenarios to generate (default: 10)")
    batch.add_argument("--seed", type=int, default=0,
                       help="seed of the first generated scenario (default: 0)")
    batch.add_argument("--param", action="append", default=[], metavar="KEY=V1,V2",
                       help="sweep a [planning] key or an object key (every controllable "
                            "object; NAME.KEY for one object); repeat for a cross product")
    batch.add_argument("--scheduler", metavar="ADDRESS",
                       help="run on this Dask scheduler (tcp://host:8786) instead of a "
                            "local cluster")
    batch.add_argument("--workers", type=_positive_int,
                       help="worker processes of the local cluster (default: the cores)")
    batch.add_argument("--threads", type=_positive_int,
                       help="Taichi threads per worker (default: cores / workers)")
    batch.add_argument("--task-timeout", type=_positive_float, metavar="S",
                       help="seconds a task may take; past it, it is failed and its worker "
                            "restarted (default: no limit)")
    batch.add_argument("--keep-plans", action="store_true",
                       help="also write each task's plan file into DIR/plans/")
    batch.add_argument("-o", "--output", metavar="DIR", default="reports/batch",
                       help="directory for the results (default: reports/batch)")
    batch.set_defaults(func=_cmd_batch)

    scale = sub.add_parser("scale", help="time the relaxation against fast marching by grid size")
    scale.add_argument("--sizes", type=_int_list, default="256,512,1024",
                       help="grid sizes N (N x N cells), comma-separated (default: 256,512,1024)")
    scale.add_argument("--threads", type=_int_list, default="1,2",
                       help="CPU thread counts, comma-separated (default: 1,2)")
    scale.add_argument("--solvers", type=_solver_list, default="relax,fmm,skfmm",
                       help="solvers among relax, fmm, skfmm (default: all three)")
    scale.add_argument("--grid", choices=["paper2", "random"], default="paper2",
                       help="paper2: object1's STG in paper example 2; random: 30 rectangles")
    scale.add_argument("--repeats", type=_positive_int, default=3,
                       help="timed solves per case (default: 3)")
    scale.add_argument("-o", "--output", metavar="DIR", default="reports/scaling",
                       help="directory for the CSVs and index.html (default: reports/scaling)")
    scale.add_argument("--fleet", type=_int_list, default="8,16,32",
                       help="robot counts of the fleet planning benchmark on the page "
                            "(default: 8,16,32)")
    scale.add_argument("--fleet-processes", type=_int_list, default="1,2",
                       help="plan the fleet benchmark with each of these counts of worker "
                            "processes (1: in one process; default: 1,2)")
    scale.add_argument("--no-fleet", action="store_true", help="leave the fleet benchmark out")
    scale.set_defaults(func=_cmd_scale)

    _add_generate(sub)

    bench = sub.add_parser("bench", help="benchmark a pipeline stage (eikonal: the solvers)")
    stages = bench.add_subparsers(dest="stage", required=True, metavar="STAGE")
    eikonal = stages.add_parser(
        "eikonal", help="relax (each thread count), fmm and scikit-fmm, by grid size")
    eikonal.add_argument("--sizes", type=_int_list, default="512,1024,2048",
                         help="grid sizes N (N x N), comma-separated (default: 512,1024,2048)")
    eikonal.add_argument("--repeats", type=_positive_int, default=7,
                         help="timed solves after the first call; the median is shown "
                              "(default: 7)")
    eikonal.add_argument("--grid", choices=["paper2", "random", "both"], default="both",
                         help="paper2: object1's STG in paper example 2; random: 30 "
                              "rectangles; both (default)")
    eikonal.add_argument("--threads", type=_int_list, default="1,2",
                         help="relax thread counts, each in its own process (default: 1,2)")
    eikonal.add_argument("--arch", help="Taichi backend for the workers (default: cpu)")
    eikonal.add_argument("--csv", metavar="FILE", help="also write the table as CSV")
    eikonal.set_defaults(func=_cmd_bench)
    fleet = stages.add_parser(
        "plan", help="plan and verify lane-crossing fleets by size (per stage, robot, pair)")
    fleet.add_argument("--robots", type=_int_list, default="8,16,32,64,128",
                       help="fleet sizes, comma-separated (default: 8,16,32,64,128); "
                            "obstacles: twice the robots")
    fleet.add_argument("--density", choices=["dense", "sparse", "both"], default="sparse",
                       help="dense: every obstacle crosses every lane; sparse (default): "
                            "one or two lanes each; both")
    fleet.add_argument("--repeats", type=_positive_int, default=1,
                       help="timed runs per size; the median is shown (default: 1)")
    fleet.add_argument("--seed", type=int, default=1, help="fleet seed (default: 1)")
    fleet.add_argument("--seeds", type=_positive_int, default=1,
                       help="fleets per size, seeds --seed, --seed + 1, ...; a row sums "
                            "them (default: 1)")
    fleet.add_argument("--profile", choices=[k.value for k in ProfileKind],
                       help="the planner's profile (default: the scenario's, optimal)")
    _add_runtime_options(fleet)
    _add_processes_option(fleet)
    fleet.add_argument("--csv", metavar="FILE", help="also write the table as CSV")
    fleet.set_defaults(func=_cmd_bench_plan)
    engine = stages.add_parser(
        "batch", help="tigrid batch on a local cluster against the same tasks in one process")
    engine.add_argument("--family", default="crossing",
                        help="scenario family to generate (default: crossing)")
    engine.add_argument("--count", type=_positive_int, default=200,
                        help="scenarios, one task each (default: 200)")
    engine.add_argument("--seed", type=int, default=0, help="first seed (default: 0)")
    engine.add_argument("--workers", type=_positive_int, default=2,
                        help="worker processes (default: 2)")
    engine.add_argument("-o", "--output", metavar="DIR", default="reports/bench-batch",
                        help="directory for the scenarios and the batch's results "
                             "(default: reports/bench-batch)")
    engine.set_defaults(func=_cmd_bench_batch)
    quality = stages.add_parser(
        "quality", help="speed-profile quality of both profiles against an independent "
                        "reference (random scenarios)")
    quality.add_argument("--count", type=_positive_int, default=50,
                         help="scenarios of the random family (default: 50)")
    quality.add_argument("--seed", type=int, default=0, help="first seed (default: 0)")
    _add_runtime_options(quality)
    quality.add_argument("--csv", metavar="FILE", help="also write the per-robot table as CSV")
    quality.set_defaults(func=_cmd_bench_quality)
    return parser


def _cmd_bench_quality(args: argparse.Namespace) -> int:
    from tigrid.study import harness, quality

    _configure_runtime(args.arch, args.threads)
    if args.csv:
        check_writable(args.csv)
    print(harness.load_line())
    table = quality.bench_quality(
        args.count, args.seed, progress=lambda text: print(f"  {text}", file=sys.stderr))
    print(quality.summary(table).to_string(index=False))
    print(harness.load_line("end"))
    if args.csv:
        write_atomic(args.csv, table.to_csv(index=False))
        print(f"csv: {args.csv}")
    return 0


def _cmd_bench_plan(args: argparse.Namespace) -> int:
    import pandas as pd

    from tigrid.study import bench_plan, harness

    _configure_runtime(args.arch, args.threads)
    if args.csv:
        check_writable(args.csv)
    densities = ("dense", "sparse") if args.density == "both" else (args.density,)
    print(harness.load_line())
    tables = []
    for density in densities:
        table = bench_plan.bench_plan(
            args.robots, density, args.repeats, args.seed,
            progress=lambda text: print(f"  running {text}", file=sys.stderr),
            profile=args.profile, seeds=args.seeds, processes=args.processes)
        print(bench_plan.format_table(table))
        print(f"{density}: time grows as robots^{bench_plan.exponent(table):.2f}; median "
              f"{table['ms_per_pair'].median():.3g} ms per interacting pair; CPU time "
              f"{table['cpu_per_wall'].min():.2f}-{table['cpu_per_wall'].max():.2f}x the "
              f"wall time")
        tables.append(table)
    print(harness.load_line("end"))
    if args.csv:
        write_atomic(args.csv, pd.concat(tables).to_csv(index=False))
        print(f"csv: {args.csv}")
    return 0


def _add_generate(sub) -> None:
    """``tigrid generate FAMILY ...``: one subcommand per family, options from its list."""
    from tigrid.study.families import FAMILIES

    generate = sub.add_parser("generate", help="write a generated scenario (a seeded family)")
    families = generate.add_subparsers(dest="family", required=True, metavar="FAMILY")
    for family in FAMILIES.values():
        parser = families.add_parser(family.name, help=family.help)
        for option in family.options:
            parser.add_argument(f"--{option.name}", type=option.type, default=option.default,
                                choices=option.choices, help=option.help)
        parser.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
        parser.add_argument("--count", type=_positive_int,
                            help="write this many scenarios, seeds S, S+1, ..., into the "
                                 "directory -o DIR as NAME.toml")
        parser.add_argument("-o", "--output", required=True, metavar="FILE|DIR",
                            help="scenario TOML file to write (with --count: a directory)")
        parser.set_defaults(func=_cmd_generate, options=family.options)


def _cmd_generate(args: argparse.Namespace) -> int:
    from tigrid.files import write_atomic
    from tigrid.model.scenario import parse_scenario
    from tigrid.study.families import generate, to_toml

    parameters = {option.name: getattr(args, option.name) for option in args.options}
    if args.count:
        from tigrid.study.families import write_family

        check_writable(Path(args.output) / "scenario.toml" if os.path.isdir(args.output)
                       else args.output)
        try:
            paths = write_family(args.family, args.seed, args.count, args.output, **parameters)
        except ValueError as exc:
            raise ScenarioError(f"command line: {exc}") from None
        print(f"{args.family}: {len(paths)} scenarios (seeds {args.seed} to "
              f"{args.seed + args.count - 1}) written to {args.output}/")
        return 0
    try:
        data = generate(args.family, args.seed, **parameters)
    except ValueError as exc:
        raise ScenarioError(f"command line: {exc}") from None
    check_writable(args.output)
    parse_scenario(data, source=args.output)  # what is written must load
    write_atomic(args.output, to_toml(data))
    print(f"{args.family}: {data['name']}: {len(data['object'])} objects written to "
          f"{args.output}")
    return 0


def _int_list(text: str) -> list[int]:
    try:
        values = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a comma-separated list of integers: {text!r}") \
            from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"must be integers >= 1, got {text!r}")
    return values


def _positive_int(text: str) -> int:
    (value,) = _int_list(text)
    return value


def _solver_list(text: str) -> list[str]:
    from tigrid.study.scaling import SOLVERS

    values = [part.strip() for part in text.split(",") if part.strip()]
    unknown = [v for v in values if v not in SOLVERS]
    if not values or unknown:
        raise argparse.ArgumentTypeError(
            f"solvers must be among {', '.join(SOLVERS)}, got {text!r}")
    return values


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def _add_param_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                        help="set a [planning] key or an object key (every controllable "
                             "object; NAME.KEY for one object), as if written in the file")


def _load(args: argparse.Namespace) -> Scenario:
    """The scenario of ``args.scenario`` with its ``--param`` values set."""
    from tigrid.model.overrides import Param, load_variant

    values = {}
    for text in args.param:
        param = Param.parse(text)
        if len(param.values) > 1:
            raise ScenarioError(f"--param {text}: one value per key here (sweeps are for "
                                f"tigrid batch)")
        values[param.key] = param.values[0]
    scenario = load_variant(args.scenario, values)
    if getattr(args, "max_cells", None) is not None:
        scenario = dataclasses.replace(scenario, planning=scenario.planning.override(
            "--max-cells", max_cells=args.max_cells))
    return scenario


def _add_processes_option(parser: argparse.ArgumentParser, also: str = "") -> None:
    parser.add_argument("--processes", type=_positive_int, default=1,
                        help="plan robots that cannot depend on each other in this many "
                             "worker processes, one Taichi thread each (default: 1, in "
                             f"this process){also}")


def _add_runtime_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--max-cells", type=_positive_float, metavar="N",
                        help="size budget: the most STG cells (and cells / 10 samples) one "
                             "run may build (default: [planning] max_cells, 2e7)")
    parser.add_argument("--arch", help="Taichi backend: cpu (default), cuda, vulkan, metal, gpu")
    parser.add_argument("--threads", type=int, help="CPU threads (default: all cores)")


def _configure_runtime(arch: str | None, threads: int | None) -> None:
    from tigrid import runtime

    try:
        runtime.configure(arch, threads)
        runtime.settings()
    except ValueError as exc:
        raise ScenarioError(f"command line: {exc}") from None


def _cmd_plan(args: argparse.Namespace) -> int:
    from tigrid import pipeline

    scenario = _load(args)
    _configure_runtime(args.arch, args.threads)
    check_writable(args.output)  # before the work, not after it
    # The planner verifies every object it plans; the plan file needs nothing more.
    result = pipeline.run(scenario, solver=args.solver, objective=args.objective,
                          profile=args.profile,
                          regions=args.regions, ds=args.ds, verify=False, details=False,
                          processes=args.processes).plan
    result.write(args.output)
    _warn_fallback()
    if args.json:
        sys.stdout.write(result.to_json())
    else:
        _print_plan(result, [("plan", args.output)])
    return EXIT_INFEASIBLE if result.infeasible else 0


def _print_plan(plan, written: list[tuple[str, object]]) -> None:
    """The plan's table, every infeasible object's reason, the stage timings, then what
    was written where (``plan`` and ``report`` print the same)."""
    print(f"scenario {plan.scenario!r}")
    print()
    print(plan_table(plan).to_string(index=False))
    for obj in plan.infeasible:
        print(f"{obj.name}: infeasible: {obj.reason}")
    print()
    print(timings_line(plan.timings))
    for what, path in written:
        print(f"{what} written to {path}")


def timings_line(timings: dict[str, float]) -> str:
    """The planner's stage timings in pipeline order, milliseconds."""
    from tigrid.pipeline import STAGE_LABELS, ordered_stages

    parts = [f"{STAGE_LABELS.get(key, key.removesuffix('_s'))} {value * 1e3:.0f}"
             for key, value in ordered_stages(timings).items()]
    return "stage timings [ms]: " + ", ".join(parts)


def _signed(value: float) -> str:
    """Two decimals with a sign, and zero (however it rounds) unsigned."""
    text = f"{value:+.2f}"
    return "0.00" if float(text) == 0 else text


def _warn_fallback() -> None:
    from tigrid import runtime

    message = runtime.fallback_warning()
    if message:
        print(f"tigrid: warning: {message}", file=sys.stderr)


def plan_table(result) -> pd.DataFrame:
    """One row per object: status, arrivals, delay, max |a|, speed deviation, clearance."""
    import pandas as pd

    units = result.units
    rows = []
    for obj in result.objects:
        rows.append({
            "object": obj.name,
            "status": obj.status.value,
            "desired arrival [s]": f"{obj.desired_arrival:.2f}",
            "arrival [s]": f"{obj.arrival:.2f}",
            "delay [s]": _signed(obj.delay),
            f"max |a| [{units.acceleration}]": f"{obj.max_abs_a:.2f}",
            f"speed deviation [{units.length}]": f"{obj.speed_deviation:.2f}",
            f"min clearance [{units.length}]": "-" if not math.isfinite(obj.min_clearance)
            else f"{obj.min_clearance:.3f}",
        })
    return pd.DataFrame(rows)


def _cmd_verify(args: argparse.Namespace) -> int:
    from tigrid import pipeline

    scenario = load_scenario(args.scenario)
    result = pipeline.run(scenario, plan_file=args.plan, replan=False, details=False)
    violations = result.violations
    for violation in violations:
        print(f"violation: {violation}")
    checked = pipeline.checked_objects(result)
    if violations:
        print(f"{args.plan}: {len(violations)} violation(s)")
        return EXIT_VIOLATION
    print(f"{args.plan}: safe: {checked} controllable object(s) verified against {scenario.source}")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from tigrid import pipeline
    from tigrid.report.scenario import build_report

    scenario = _load(args)
    _configure_runtime(args.arch, args.threads)
    out_dir = args.output if args.output is not None else os.path.join(
        "reports", report_slug(scenario.name))
    check_output_dir(out_dir, ("index.html",) if args.plan else ("index.html", "plan.json"))
    result = pipeline.run(scenario, plan_file=args.plan, processes=args.processes)
    _warn_fallback()
    shown = result.plan
    path = build_report(result, out_dir, processes=args.processes)
    written = [("report", path)]
    if not args.plan:
        shown.write(path.parent / "plan.json")
        written.insert(0, ("plan", path.parent / "plan.json"))
    _print_plan(shown, written)
    return EXIT_INFEASIBLE if shown.infeasible else 0


def report_slug(name: str) -> str:
    """The default report folder's name for a scenario ``name``: letters, digits, ``.``,
    ``_`` and ``-`` only (runs of anything else become one ``-``), never empty, never
    ``.`` or ``..``, so ``reports/<slug>`` always lies inside ``reports/``."""
    slug = re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip("-.")
    return slug or "scenario"


def _cmd_export(args: argparse.Namespace) -> int:
    from tigrid.model.export import export_chunks
    from tigrid.model.plan import load_plan

    plan = load_plan(args.plan)
    if args.output:
        check_writable(args.output)
    chunks = export_chunks(plan, args.format)
    if args.output:
        write_atomic(args.output, chunks)
        rows = sum(len(obj.samples) for obj in plan.objects)
        print(f"{rows} samples of {len(plan.objects)} objects written to {args.output}",
              file=sys.stderr)
    else:
        _write_stdout(chunks)
    return 0


def _write_stdout(chunks) -> None:
    """UTF-8 ``chunks`` to standard output: its byte stream when it has one."""
    stream = getattr(sys.stdout, "buffer", None)
    if stream is None:  # e.g. redirected to a StringIO
        sys.stdout.writelines(chunk.decode() for chunk in chunks)
        return
    sys.stdout.flush()
    stream.writelines(chunks)
    stream.flush()


def _cmd_batch(args: argparse.Namespace) -> int:
    import pandas as pd

    from tigrid.model.overrides import Param
    from tigrid.study import batch

    params = [Param.parse(text) for text in args.param]
    if not args.inputs and not args.generate:
        raise ScenarioError("tigrid batch: no scenarios (give files, directories or "
                            "--generate FAMILY)")
    files = batch.scenario_files(args.inputs)
    check_output_dir(args.output, ())
    if args.generate:
        from tigrid.study.families import FAMILIES, write_family

        if args.generate not in FAMILIES:
            raise ScenarioError(f"--generate: unknown family {args.generate!r}; known: "
                                f"{', '.join(FAMILIES)}")
        os.makedirs(args.output, exist_ok=True)
        files += [str(path) for path in write_family(
            args.generate, args.seed, args.count, os.path.join(args.output, "scenarios"))]
    tasks = batch.expand(files, params)
    command = " ".join(["tigrid", "batch", *sys.argv[2:]]) if sys.argv[1:2] == ["batch"] else ""
    with batch.open_cluster(args.scheduler, args.workers, args.threads) as client:
        workers = len(client.scheduler_info(n_workers=-1)["workers"])
        print(f"{len(tasks)} task(s) on {workers} worker(s) at {client.scheduler.address}; "
              f"{batch.dashboard_line(client)}", file=sys.stderr)
        result = batch.run_batch(tasks, args.output, client, timeout=args.task_timeout,
                                 keep_plans=args.keep_plans, progress=sys.stderr,
                                 command=command)
    summary = pd.read_csv(result.paths["summary_csv"])
    if len(summary):
        shown = summary[["params", "tasks", "failed_tasks", "success_rate", "delay_p50",
                         "delay_p90", "clearance_min"]]
        print(shown.to_string(index=False, na_rep="-", float_format="{:.3g}".format))
    print(f"{result.ran} task(s) run, {result.skipped} already finished, {result.failed} "
          f"failed, in {result.wall_s:.1f} s")
    print(f"results: {result.paths['results']} (and .csv)\npage: {result.paths['html']}")
    if result.interrupted:
        print("tigrid: interrupted: the finished tasks are written; rerun the same command "
              "to go on", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


def _cmd_scale(args: argparse.Namespace) -> int:
    import pandas as pd

    from tigrid.study.scaling import run_study

    try:
        paths = run_study(args.sizes, args.threads, args.solvers, args.grid, args.repeats,
                          args.output, fleet=() if args.no_fleet else args.fleet,
                          fleet_processes=args.fleet_processes)
    except ValueError as exc:
        raise ScenarioError(f"command line: {exc}") from None
    except RuntimeError as exc:  # a worker failed: its last lines of stderr say why
        print(f"tigrid: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1
    summary = pd.read_csv(paths["summary"])
    print(summary.to_string(index=False, float_format="{:.4g}".format))
    print()
    print(pd.read_csv(paths["fit"]).to_string(index=False, float_format="{:.3g}".format))
    print()
    print(pd.read_csv(paths["floor"]).to_string(index=False, float_format="{:.3g}".format))
    if "fleet" in paths:
        print()
        print(pd.read_csv(paths["fleet"]).to_string(index=False, float_format="{:.3g}".format))
    print()
    print(f"runs: {paths['runs']}\nsummary: {paths['summary']}\npage: {paths['html']}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from tigrid import runtime
    from tigrid.study import bench, harness

    if args.arch:
        _configure_runtime(args.arch, None)
        os.environ["TIGRID_ARCH"] = runtime.settings()["arch"]  # the workers read it
    grids = harness.GRIDS if args.grid == "both" else (args.grid,)
    print(harness.load_line())
    bar = harness.Progress()
    try:
        floor = harness.memory_floor(args.threads)
        print(harness.floor_line(floor))
        rows = bench.bench_eikonal(args.sizes, grids, args.threads, args.repeats, progress=bar,
                                   floor=floor)
    except ValueError as exc:
        raise ScenarioError(f"command line: {exc}") from None
    except RuntimeError as exc:  # a worker failed: its last lines of stderr say why
        bar.close()
        print(f"tigrid: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1
    bar.close()
    print(bench.format_table(rows))
    print(bench.pinned_line(rows))
    print(harness.load_line("end"))
    if args.csv:
        bench.write_csv(rows, args.csv)
        print(f"csv: {args.csv}")
    return 0


def _cmd_bench_batch(args: argparse.Namespace) -> int:
    from tigrid.study import batch, harness
    from tigrid.study.families import FAMILIES, write_family

    if args.family not in FAMILIES:
        raise ScenarioError(f"--family: unknown family {args.family!r}; known: "
                            f"{', '.join(FAMILIES)}")
    check_output_dir(args.output, ())
    os.makedirs(args.output, exist_ok=True)
    files = write_family(args.family, args.seed, args.count,
                         os.path.join(args.output, "scenarios"))
    tasks = batch.expand([str(path) for path in files], [])
    # The next seeds, for the processes that have their kernels: no cache of the first helps.
    again = batch.expand([str(path) for path in write_family(
        args.family, args.seed + args.count, args.count,
        os.path.join(args.output, "scenarios-again"))], [])
    print(harness.load_line())
    numbers = batch.measure_engine(tasks, args.workers, args.output, again=again)
    print(harness.load_line("end"))
    n = numbers["tasks"]
    print(f"{n} {args.family} tasks on {numbers['workers']} workers (wall time, speed-up over "
          f"one process, sum of the tasks' own times):")
    print(f"  one process, result files included: {numbers['sequential_s']:.1f} s; "
          f"tasks {numbers['planning_s']:.1f} s")
    print(f"  plain processes, no engine (the machine's ceiling): {numbers['ceiling_s']:.1f} s, "
          f"{numbers['ceiling_speedup']:.2f}x; tasks {numbers['ceiling_planning_s']:.1f} s")
    print(f"  LocalCluster, end to end: {numbers['batch_s']:.1f} s, {numbers['speedup']:.2f}x "
          f"(start-up {numbers['startup_s']:.1f} s); tasks {numbers['batch_planning_s']:.1f} s")
    print(f"  LocalCluster, first submission to last result: {numbers['tasks_s']:.1f} s, "
          f"{numbers['tasks_speedup']:.2f}x; engine overhead "
          f"{numbers['overhead_per_task_s'] * 1e3:.0f} ms per task")
    print(f"  first task of each process (kernel compilation, first imports): one process "
          f"{numbers['first_task_s']:.2f} s, plain processes {numbers['ceiling_first_task_s']:.2f}"
          f" s, LocalCluster workers {numbers['batch_first_task_s']:.2f} s (means)")
    print(f"  {numbers['again_tasks']} more tasks (the next seeds) in the same processes, "
          f"kernels compiled: one process {numbers['again_sequential_s']:.1f} s, LocalCluster "
          f"{numbers['again_batch_s']:.1f} s, {numbers['again_speedup']:.2f}x")
    return 0


def _cmd_check(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    objects = _object_rows(scenario)
    conflicts = nominal_conflicts(scenario)
    if args.json:
        print(json.dumps({"scenario": scenario.name, "source": scenario.source,
                          "units": scenario.units.to_dict(), "objects": objects,
                          "conflicts": [_conflict_dict(c) for c in conflicts]}, indent=2))
        return 0
    print(f"scenario {scenario.name!r} ({scenario.source}): {len(objects)} objects, "
          f"{len(conflicts)} nominal conflicts")
    print()
    table = _object_table(objects, scenario.units)
    print(table.to_string(index=False, na_rep="-", float_format="{:.2f}".format))
    if conflicts:
        print()
        print(_conflict_table(conflicts, scenario.units).to_string(index=False))
    return 0


def _object_rows(scenario: Scenario) -> list[dict]:
    rows = []
    for obj in scenario.controllable() + scenario.uncontrolled():
        length = path_of(obj).length
        rows.append({"name": obj.name, "controllable": obj.controllable,
                     "priority": obj.priority, "radius": obj.radius, "speed": obj.speed,
                     "start_time": obj.start_time, "length": length,
                     "nominal_arrival": obj.start_time + length / obj.speed,
                     "desired_arrival": desired_arrival(obj) if obj.controllable else None})
    return rows


def _conflict_dict(c: Conflict) -> dict:
    # JSON has no inf: an overlap that never ends has t_last null.
    return {"a": c.a, "b": c.b, "t_first": c.t_first,
            "t_last": None if math.isinf(c.t_last) else c.t_last, "t_closest": c.t_closest,
            "pos_a": list(c.pos_a), "pos_b": list(c.pos_b), "distance": c.distance,
            "r_sum": c.r_sum}


def _object_table(objects: list[dict], units) -> pd.DataFrame:
    import pandas as pd

    length, time = units.length, units.time
    return pd.DataFrame({
        "name": [row["name"] for row in objects],
        "controllable": ["yes" if row["controllable"] else "no" for row in objects],
        # Obstacles have no priority; a NaN would turn the column into floats.
        "priority": ["-" if row["priority"] is None else row["priority"] for row in objects],
        f"radius [{length}]": [row["radius"] for row in objects],
        f"speed [{units.speed}]": [row["speed"] for row in objects],
        f"start time [{time}]": [row["start_time"] for row in objects],
        f"path length [{length}]": [row["length"] for row in objects],
        f"nominal arrival [{time}]": [row["nominal_arrival"] for row in objects],
        f"desired arrival [{time}]": [math.nan if row["desired_arrival"] is None
                                      else row["desired_arrival"] for row in objects],
    })


def _conflict_table(conflicts: list[Conflict], units) -> pd.DataFrame:
    import pandas as pd

    length = units.length

    def xy(p):
        return f"({p[0]:.1f}, {p[1]:.1f})"

    return pd.DataFrame({
        "pair": [f"{c.a} × {c.b}" for c in conflicts],
        "first overlap [s]": [f"{c.t_first:.2f}" for c in conflicts],
        "last overlap [s]": [f"{c.t_last:.2f}" if math.isfinite(c.t_last) else "never ends"
                             for c in conflicts],
        "closest [s]": [f"{c.t_closest:.2f}" for c in conflicts],
        f"first at (x, y) [{length}]": [xy(c.pos_a) for c in conflicts],
        f"second at (x, y) [{length}]": [xy(c.pos_b) for c in conflicts],
        f"distance [{length}]": [f"{c.distance:.2f}" for c in conflicts],
        f"sum of radii [{length}]": [f"{c.r_sum:.2f}" for c in conflicts],
    })
