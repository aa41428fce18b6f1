"""``mts-gcs`` command line.

Commands: ``plan``, ``montecarlo``, ``schema``, ``scenario from-geojson``, ``export`` (and the MAVLink commands as
they are built).  Bad input exits with status 2 and one line naming the field,
without a traceback and without writing any file.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gcs.cli import argtypes
from gcs.cli.argtypes import CliError
from gcs.cli.first_run import announce_compile, compile_first
from gcs.cli.interrupt import run_interruptible
from gcs.cli.signing import add_signing_argument, add_signing_parsers
from gcs.cli.study_args import add_study_arguments, study_settings
from gcs.files.atomic import atomic_write_text
from gcs.files.plan import plan_json_schema, write_plan
from gcs.files.scenario import ScenarioError, load_scenario, scenario_json_schema
from gcs.geo.origin import OriginError, origin_of, resolve_origin, with_origin
from gcs.search.stall import PATTERNS
from planner.optim import NAMES as OPTIMIZER_NAMES
from sitl_stub.cli import add_wind_arguments, wind_from_args

EXIT_USAGE = 2


#: Where ``mts-gcs plan`` writes without ``--out``: under ``runs/`` (git-ignored), never the working tree's top.
PLAN_DIR = Path("runs") / "plans"


def default_plan_path(scenario_name: str, optimizer: str, seed: int) -> Path:
    """``runs/plans/SCENARIO-OPTIMIZER-seedS.json``: one file per plan a seed makes (plans are deterministic).

    Examples
    --------
    >>> default_plan_path("scenario-2", "acor", 1).as_posix()
    'runs/plans/scenario-2-acor-seed1.json'
    """
    return PLAN_DIR / f"{scenario_name}-{optimizer}-seed{seed}.json"


def cmd_plan(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from planner.baselines import BASELINES, plan_baseline
    from planner.lawnmower import plan_lawnmower
    from planner.search import NoFeasibleStart, plan_mission

    scenario = load_scenario(args.scenario)
    out = Path(args.out) if args.out else default_plan_path(scenario.name, args.optimizer, args.seed)
    if not args.out:
        out.parent.mkdir(parents=True, exist_ok=True)
    if out.exists() and out.is_dir():
        raise CliError(f"--out: {out} is a directory, expected a file path like plan.json")
    if not out.parent.exists():
        raise CliError(f"--out: folder {out.parent} does not exist")
    rng = np.random.default_rng(args.seed)
    announce_compile()
    total = scenario.stop.segments if scenario.stop.mode == "segments" else None
    t0 = time.perf_counter()
    seg_times: list[float] = []
    bar = tqdm(total=total, desc=f"{scenario.name} {args.optimizer}", unit="seg", disable=args.quiet,
               file=sys.stderr)
    last = [t0]

    def on_segment(seg: object) -> None:
        now = time.perf_counter()
        seg_times.append(now - last[0])
        last[0] = now
        bar.update(1)
        bar.set_postfix(J=f"{getattr(seg, 'J', float('nan')):.1f}",
                        mass=f"{getattr(seg, 'remaining_mass_end', float('nan')):.3f}")

    if args.optimizer == "lawnmower":
        plan = plan_lawnmower(scenario, rng, seed=args.seed)
        bar.update(len(plan.segments))
    elif args.optimizer in BASELINES:
        try:
            plan = plan_baseline(scenario, args.optimizer, seed=args.seed)
        except ValueError as exc:
            bar.close()
            raise CliError(str(exc)) from None
        bar.update(len(plan.segments))
    else:
        try:
            plan = plan_mission(scenario, args.optimizer, rng, seed=args.seed, on_segment=on_segment)
        except NoFeasibleStart as exc:
            bar.close()
            raise CliError(str(exc)) from None
    bar.close()
    wall = time.perf_counter() - t0
    write_plan(plan, out)
    figs: list[Path] = []
    if args.figures:
        from gcs.study.figures import write_plan_figures

        fig_dir = Path(args.figures)
        fig_dir.mkdir(parents=True, exist_ok=True)
        figs = write_plan_figures(plan, fig_dir)
    det = plan.detection
    found = f"target found at t={det.t_s:.0f} s by {det.vehicle}" if det else "target not found"
    if scenario.target is None:
        found = "no target given"
    print(
        f"{scenario.name}: {args.optimizer} seed {args.seed}: {len(plan.segments)} segments, "
        f"{plan.duration_s:.0f} s of flight, mission ET {plan.mission_et_s:.1f} s, "
        f"remaining mass {plan.final_belief.mass:.3f}, {found}; planned in {wall:.2f} s"
    )
    print(f"wrote {out}" + (f" and {len(figs)} figures in {args.figures}" if figs else ""))
    return 0


def cmd_montecarlo(args: argparse.Namespace) -> int:
    from gcs.study.montecarlo import run_montecarlo, write_montecarlo_outputs

    scenario = load_scenario(args.scenario)
    opts = [o.strip() for o in args.optimizers.split(",") if o.strip()]
    bad = [o for o in opts if o not in OPTIMIZER_NAMES]
    if bad or not opts:
        # the Monte Carlo study compares optimisers' convergence per iteration (Figs. 9-10); a fixed pattern
        # (lawnmower, expanding-square, sector) has no iterations: plan one with `mts-gcs plan --optimizer`
        raise CliError(f"--optimizers: expected a comma list of {','.join(OPTIMIZER_NAMES)} (patterns have no "
                       f"iterations to compare; "
                       f"plan them with `mts-gcs plan --optimizer`); got {args.optimizers!r}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    announce_compile()
    settings = study_settings(args, f"monte carlo {scenario.name}", progress=not args.quiet)
    try:
        res = run_montecarlo(scenario, args.runs, opts, base_seed=args.seed, progress=not args.quiet,
                             settings=settings)
    except OSError as exc:  # the --scheduler cannot be reached
        raise CliError(str(exc)) from None
    paths = write_montecarlo_outputs(res, out)
    for run in res.runs:
        if run.error:
            print(f"{run.optimizer} seed {run.seed}: {run.error}", file=sys.stderr)
    print(f"wrote {len(paths)} files in {out}")
    return 0


SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"


def _scenario_path(text: str) -> Path:
    """A scenario file path, or the name of a shipped scenario (``scenario-2``)."""
    p = Path(text)
    if p.suffix == ".json" or p.exists():
        return p
    shipped = SCENARIO_DIR / f"{text}.json"
    if shipped.exists():
        return shipped
    names = ", ".join(sorted(q.stem for q in SCENARIO_DIR.glob("*.json")))
    raise CliError(f"--scenario: no scenario file or shipped scenario named {text!r} (shipped: {names})")


def _run_dir(arg: str | None, scenario_name: str) -> Path:
    """The run directory: ``--run-dir`` (refused if it exists and is not empty), else a new ``runs/SCENARIO-TIME``.

    A run directory is a record; nothing ever writes into an old one.  The default name gets ``-2``,
    ``-3``... when two runs start in the same second.
    """
    if arg:
        p = Path(arg)
        if p.exists() and (not p.is_dir() or any(p.iterdir())):
            raise CliError(f"--run-dir: {p} already exists; a run directory is never overwritten "
                           "(give a new path, or leave --run-dir out for runs/SCENARIO-TIME)")
        return p
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / f"{scenario_name}-{stamp}"
    p, k = base, 1
    while p.exists():
        k += 1
        p = base.with_name(f"{base.name}-{k}")
    return p


def _run_search(coro_factory: Any, run_dir: Path, sim_time: bool = False, printer: Any = None) -> int:
    import asyncio

    from gcs.search import simtime
    from gcs.search.demo import format_result
    from gcs.search.runner import CANCELLED_REASON

    try:
        # our own SIGINT handling: one cancel() of the run can be lost (gcs/cli/interrupt.py)
        def stopping() -> bool:  # the run saw the cancellation and winds down (loiter, record)
            run = getattr(printer, "run", None)
            return run is not None and run.record.end_reason == CANCELLED_REASON

        coro = run_interruptible(coro_factory(), stopping)
        record, summary = simtime.run(coro) if sim_time else asyncio.run(coro)
    except KeyboardInterrupt:
        print(f"mts-gcs: interrupted; vehicles told to loiter, outputs in {run_dir}", file=sys.stderr)
        return 130
    print(format_result(summary))
    print(f"run directory: {run_dir}")
    from gcs.search.verdict import exit_code

    return exit_code(record.verdict)  # 0 found/completed, 1 not found/aborted/failed, 3 degraded


RUN_OPTIMIZERS = (*OPTIMIZER_NAMES, *PATTERNS)  # every optimiser, then the fixed patterns


def _refuse_unflyable_pattern(scenario: Any, optimizer: str) -> None:
    """A fixed pattern that cannot even start is refused before any vehicle is touched (one line, exit 2)."""
    from gcs.search.stall import PATTERNS, plan_pattern

    if optimizer in PATTERNS:
        try:
            plan_pattern(scenario, optimizer)
        except ValueError as exc:
            raise CliError(f"--optimizer {optimizer}: {exc}") from None


def _origin(scenario: Any, flag: Any, where: str) -> Any:
    """The scenario's ``geo.origin`` or ``--origin`` (both: they must agree); neither is refused (exit 2)."""
    try:
        return resolve_origin(origin_of(scenario), flag, where)
    except OriginError as exc:
        raise CliError(str(exc)) from None


def cmd_demo(args: argparse.Namespace) -> int:
    from gcs.search.demo import DemoOptions, ProgressPrinter, demo
    from gcs.search.runner import RunError, RunOptions

    path = _scenario_path(args.scenario)
    scenario = load_scenario(path)
    origin = _origin(scenario, args.origin, str(path))
    scenario = with_origin(scenario, origin)
    run_dir = _run_dir(args.run_dir, scenario.name)
    _refuse_unflyable_pattern(scenario, args.optimizer)
    if args.sim_time and not args.headless:
        raise CliError("--sim-time: expected together with --headless (the web panel runs on the wall clock)")
    if not args.headless and args.signing_key is not None:
        raise CliError("--signing-key: expected together with --headless (the panel's demo does not sign yet)")
    if not args.headless:
        from web.cli import serve_demo

        return serve_demo(scenario, run_dir, args.speedup, args.optimizer, args.seed, loss=args.loss,
                          cut_vehicle=args.cut_vehicle, cut_at_s=args.cut_at_s, cut_duration_s=args.cut_duration_s,
                          stub_profile=args.stub_profile)
    printer = ProgressPrinter()
    opts = RunOptions(optimizer=args.optimizer, seed=args.seed, max_mission_items=args.max_mission_items,
                      upload_failure_limit=args.upload_failure_limit, link_loss_limit_s=args.link_loss_limit_s,
                      formation_law=args.formation_law)
    dopts = DemoOptions(speedup=args.speedup, loss=args.loss, seed=args.seed, cut_vehicle=args.cut_vehicle,
                        cut_at_wall_s=args.cut_at_s, cut_duration_s=args.cut_duration_s,
                        stub_profile=args.stub_profile, origin=origin, wind=wind_from_args(args),
                        arduplane_dynamics=args.arduplane_dynamics, signing=args.signing_key)
    compile_first()  # before the fleet starts: a worker compiling in flight costs the formation
    print(f"mts-gcs demo: {scenario.name}, 3 simulated ArduPlanes ({args.stub_profile} profile) at speed-up "
          f"{args.speedup:g}{' on a simulated clock' if args.sim_time else ''}, run dir {run_dir}",
          file=sys.stderr)
    try:
        return _run_search(lambda: demo(scenario, run_dir, opts, dopts, on_event=printer,
                                        on_run=lambda r: setattr(printer, "run", r)), run_dir, args.sim_time,
                           printer)
    except RunError as exc:
        raise CliError(str(exc)) from None


def cmd_fly(args: argparse.Namespace) -> int:
    from gcs.search.demo import ProgressPrinter, fly
    from gcs.search.runner import RunError, RunOptions

    scenario = load_scenario(args.scenario)
    origin = _origin(scenario, args.origin, str(args.scenario))
    urls = [str(u) for u in args.vehicles]
    if len(urls) != 3:
        raise CliError(f"--vehicles: expected 3 comma-separated URLs (leader, follower 1, follower 2), got {len(urls)}")
    run_dir = _run_dir(args.run_dir, scenario.name)
    _refuse_unflyable_pattern(scenario, args.optimizer)
    printer = ProgressPrinter()
    compile_first()
    opts = RunOptions(optimizer=args.optimizer, seed=args.seed, fence=args.fence,
                      max_mission_items=args.max_mission_items, upload_failure_limit=args.upload_failure_limit,
                      link_loss_limit_s=args.link_loss_limit_s, formation_law=args.formation_law,
                      speed_time_constant_s=args.speed_time_constant_s)
    try:
        return _run_search(lambda: fly(scenario, urls, origin, run_dir, opts, on_event=printer,
                                       on_run=lambda r: setattr(printer, "run", r), signing=args.signing_key),
                           run_dir, printer=printer)  # fmt: skip
    except RunError as exc:
        raise CliError(str(exc)) from None


def _add_run_limits(p: argparse.ArgumentParser) -> None:
    """Mission capacity and what makes a run ``degraded`` (exit 3; see :mod:`gcs.search.verdict`)."""
    p.add_argument("--max-mission-items", type=argtypes.integer(minimum=20), default=600,
                   help="most mission items a vehicle may hold (rolling window; default 600, under ArduPlane "
                        "SITL's 655; a NO_SPACE teaches the GCS less)")
    p.add_argument("--upload-failure-limit", type=argtypes.integer(minimum=1), default=3,
                   help="consecutive failed uploads of a vehicle that make the run degraded (default 3)")
    p.add_argument("--link-loss-limit-s", type=argtypes.positive_float, default=30.0,
                   help="a link lost longer than this (wall s) makes the run degraded (default 30)")
    p.add_argument("--formation-law", choices=("lag", "slot"), default="slot",
                   help="follower speed law: slot (default: the airspeed schedule of the planned speed profile "
                        "for the airframe's speed lag plus a PID on the slot error; needs >= 5 Hz positions) or "
                        "lag (the old law: proportional on the plan lag)")


def cmd_schema(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CliError(f"--out: {out} exists and is not a folder")
    names = ("scenario.schema.json", "plan.schema.json")
    existing = [out / n for n in names if (out / n).exists()]
    if existing and not args.force:
        raise CliError(f"--out: {existing[0]} exists; pass --force to overwrite (the shipped schemas/ are the "
                       "reference files)")
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "scenario.schema.json", json.dumps(scenario_json_schema(), indent=2) + "\n")
    atomic_write_text(out / "plan.schema.json", json.dumps(plan_json_schema(), indent=2) + "\n")
    print(f"wrote {out / 'scenario.schema.json'} and {out / 'plan.schema.json'}")
    return 0


class _VersionAction(argparse.Action):
    """``--version``: the package version and the git commit (read only when asked: it runs git)."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: Any) -> None:
        kwargs.setdefault("nargs", 0)
        kwargs.setdefault("default", argparse.SUPPRESS)
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        from gcs.study.provenance import version_text

        print(version_text())
        parser.exit(0)


def _parse(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace:
    """Parse ``argv``; an unknown flag is refused by its sub-command (``mts-gcs demo: error: ...``)."""
    args, extra = parser.parse_known_args(argv)
    if extra:
        sub = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
        owner = sub.choices.get(getattr(args, "command", None) or "", parser) if sub is not None else parser
        owner.error(f"unrecognized arguments: {' '.join(extra)}")
    return args


def build_parser() -> argparse.ArgumentParser:
    p = argtypes.ArgumentParser(prog="mts-gcs", description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--version", action=_VersionAction, help="print the package version and git commit, then exit")
    sub = p.add_subparsers(dest="command", required=True)

    pl = sub.add_parser("plan", help="plan a minimum-time search mission")
    pl.add_argument("scenario", help="scenario JSON file")
    pl.add_argument("--seed", type=argtypes.seed, default=1)
    pl.add_argument("--optimizer", choices=RUN_OPTIMIZERS,
                    default="acor")
    pl.add_argument("--out", default=None,
                    help="plan file to write (default runs/plans/SCENARIO-OPTIMIZER-seedS.json)")
    pl.add_argument("--figures", metavar="DIR", help="write PNG figures into DIR")
    pl.add_argument("--quiet", action="store_true", help="no progress bar")
    pl.set_defaults(func=cmd_plan)

    mc = sub.add_parser("montecarlo", help="repeat plans over seeds (Figs. 9-10)")
    mc.add_argument("scenario")
    mc.add_argument("--runs", type=argtypes.positive_int, default=20)
    mc.add_argument("--optimizers", default="acor,pso")
    mc.add_argument("--seed", type=argtypes.seed, default=0, help="first seed")
    mc.add_argument("--out", default="out/montecarlo", help="output folder")
    mc.add_argument("--quiet", action="store_true")
    add_study_arguments(mc)
    mc.set_defaults(func=cmd_montecarlo)

    dm = sub.add_parser("demo", help="closed-loop search against 3 simulated ArduPlanes (the main job)")
    dm.add_argument("--scenario", default="scenario-2", help="shipped scenario name or JSON path")
    dm.add_argument("--speedup", type=argtypes.speedup, default=20.0,
                    help="simulated seconds per wall second, in (0, 1000] (default 20; serve --speedup alike)")
    dm.add_argument("--headless", action="store_true", help="no web panel")
    dm.add_argument("--sim-time", action="store_true",
                    help="with --headless: run the stub fleet and the GCS in lockstep on a simulated clock "
                         "(deterministic for a seed at any machine speed; planning takes no simulated time)")
    dm.add_argument("--seed", type=argtypes.seed, default=1)
    dm.add_argument("--optimizer", choices=RUN_OPTIMIZERS, default="acor",
                    help="acor, pso or acor+ (receding horizon, with the stall detector) or a fixed pattern flown "
                         "segment by segment: lawnmower, expanding-square, sector")
    dm.add_argument("--run-dir", help="output folder (default runs/SCENARIO-TIME)")
    dm.add_argument("--loss", type=argtypes.probability, default=0.0, help="simulated packet loss per direction")
    dm.add_argument("--cut-vehicle", type=int, choices=[0, 1, 2], help="cut this vehicle's link once")
    dm.add_argument("--cut-at-s", type=argtypes.positive_float, default=3.0, help="wall seconds before the cut")
    dm.add_argument("--cut-duration-s", type=argtypes.positive_float, default=5.0)
    add_wind_arguments(dm)
    dm.add_argument("--arduplane-dynamics", action="store_true",
                    help="the simulated aircraft answer speed and bank demands as ArduPlane SITL does (TECS, roll lag)")
    dm.add_argument("--stub-profile", choices=["arduplane", "kind"], default="arduplane",
                    help="what the simulated autopilots behave like: ArduPlane (normalised downloads, home as "
                         "item 0, 655-item capacity, 1 Hz until asked, own boot clocks; booted long ago) or the "
                         "kind stub (default arduplane)")  # fmt: skip
    dm.add_argument("--origin", type=argtypes.origin, metavar="LAT,LON,ALT",
                    help="where the simulated fleet flies when the scenario has no geo.origin (must agree with it "
                         "when it has one)")
    _add_run_limits(dm)
    add_signing_argument(dm)
    dm.set_defaults(func=cmd_demo)

    fl = sub.add_parser("fly", help="closed-loop search against existing vehicles")
    fl.add_argument("scenario")
    fl.add_argument("--vehicles", type=argtypes.link_urls, required=True,
                    help="URL1,URL2,URL3 (udp:HOST:PORT, udpin:..., tcp:...)")
    fl.add_argument("--origin", type=argtypes.origin, metavar="LAT,LON,ALT",
                    help="the local frame's origin when the scenario has no geo.origin (must agree with it "
                         "when it has one)")
    fl.add_argument("--seed", type=argtypes.seed, default=1)
    fl.add_argument("--optimizer", choices=RUN_OPTIMIZERS, default="acor",
                    help="acor, pso or acor+ (receding horizon, with the stall detector) or a fixed pattern flown "
                         "segment by segment: lawnmower, expanding-square, sector")
    fl.add_argument("--fence", action="store_true", help="also upload the geofence")
    fl.add_argument("--run-dir")
    _add_run_limits(fl)
    fl.add_argument("--speed-time-constant-s", type=argtypes.positive_float, default=6.0,
                    help="the followers' airspeed lag behind a DO_CHANGE_SPEED (first-order, s) the slot law "
                         "plans its speed commands for (default 6: ArduPlane SITL's TECS, measured)")
    add_signing_argument(fl)
    fl.set_defaults(func=cmd_fly)

    from sitl_stub.cli import add_sitl_parser

    add_sitl_parser(sub)
    from gcs.cli.mission import add_download_parser, add_upload_parser

    add_upload_parser(sub)
    add_download_parser(sub)
    from gcs.cli.geo import add_export_parser, add_scenario_parser

    add_scenario_parser(sub)
    add_export_parser(sub)
    from gcs.cli.replay import add_replay_parser

    add_replay_parser(sub)
    from web.cli import add_serve_parser

    add_serve_parser(sub)
    add_signing_parsers(sub)

    sc = sub.add_parser("schema", help="write the JSON Schemas of scenario and plan files")
    sc.add_argument("--out", default="schemas", help="folder to write (default schemas)")
    sc.add_argument("--force", action="store_true", help="overwrite schema files that exist")
    sc.set_defaults(func=cmd_schema)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = _parse(parser, argv)
    try:
        rc: int = args.func(args)
        return rc
    except (ScenarioError, CliError) as exc:
        print(f"mts-gcs: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("mts-gcs: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
