"""The `graphslam` command line."""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Optional

import typer

from common.settings import (
    ConfigError,
    deep_merge,
    dump_config,
    load_config,
    parse_overrides,
)
from common.types import Pose2
from graphslam.metrics import (
    MetricsError,
    absolute_trajectory_error,
    relative_motion_error,
)
from graphslam.readers import LogError
from graphslam.trajectory import TrajectoryError, read_tum
from node.config import MapConfig

if TYPE_CHECKING:
    from node.live_view import LiveView

# rich_markup_mode=None: help texts are plain, so units like [m] and "[x, y, theta]" are not read as markup
app = typer.Typer(
    help="Swarm graph-SLAM: pose-graph maps from logs, simulated swarms and robots.",
    no_args_is_help=True, add_completion=False, rich_markup_mode=None,
)
eval_app = typer.Typer(help="Trajectory and map metrics.", no_args_is_help=True, rich_markup_mode=None)
app.add_typer(eval_app, name="eval")

#: errors that are the user's input, reported in one line without a traceback
USER_ERRORS = (LogError, ConfigError, TrajectoryError, MetricsError, ValueError, OSError)

#: the help of every command's --serve
SERVE_HELP = "serve a live web view on [HOST:]PORT (127.0.0.1 unless HOST is named): maps, poses, decisions, progress"


@contextmanager
def _serving(address: str | None, title: str) -> Iterator[LiveView | None]:
    """The live view on ``address`` (None: no view) while the command runs; it says finished when the body is done."""
    if address is None:
        yield None
        return
    from node.live_view import LiveView, parse_address

    view = LiveView(*parse_address(address), title=title).start()
    typer.echo(f"live view: {view.url}", err=True)
    try:
        yield view
        view.finish()
    finally:
        view.close()


def fail(message: str, code: int = 2) -> None:
    """One line on stderr and exit ``code`` (2: the user's input; 1: the run failed)."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code=code)


@app.command("map")
def map_command(
    log: Path = typer.Argument(..., help="CARMEN log (.clf/.log, optionally .gz), ROS 1 bag, or ROS 2 bag"),
    out: Path = typer.Option(Path("out/map"), "--out", "-o", help="output directory"),
    config: Optional[Path] = typer.Option(None, "--config", "-c", help="YAML overlay of `graphslam config`"),
    max_usable_range: Optional[float] = typer.Option(None, help="rasterise returns up to this range [m]"),
    initial_pose: Optional[str] = typer.Option(None, help="known initial pose X,Y,THETA"),
    scan_topic: Optional[str] = typer.Option(None, help="bags: the LaserScan topic, when there are several"),
    odom_topic: Optional[str] = typer.Option(None, help="bags: the Odometry topic, when there are several"),
    progress: bool = typer.Option(True, help="show a progress line"),
) -> None:
    """Map one robot's recorded log: map.yaml + map.<n>.pgm, map.png, trajectory.tum, summary.json."""
    from node.offline import map_log

    try:
        overrides: dict = {"reader": {k: v for k, v in (("scan_topic", scan_topic), ("odom_topic", odom_topic)) if v}}
        if max_usable_range is not None:
            overrides["grid"] = {"max_usable_range": max_usable_range}
        if initial_pose is not None:
            try:
                p = Pose2.parse(initial_pose)
            except ValueError as exc:
                raise ValueError(f"--initial-pose: {exc}") from None
            overrides["initial_pose"] = (p.x, p.y, p.theta)
        cfg = load_config(MapConfig, config, overrides)
        summary = map_log(log, out, cfg, progress=progress and sys.stderr.isatty())
    except USER_ERRORS as exc:
        fail(str(exc))
    slam = summary["slam"]
    if slam["scans"] == 0:
        skipped = ", ".join(f"{n} {reason}" for reason, n in summary["reader"].items() if reason not in ("scans", "odometry"))
        fail(f"{log}: no usable scans ({skipped or 'no laser records'}); details in {out / 'summary.json'}")
    typer.echo(
        f"{slam['scans']} scans, {slam['keyframes']} keyframes, "
        f"{slam['loop_closures']['accepted']} loop closures, {summary['wall_time_s']:.1f} s wall "
        f"({summary['real_time_factor']}x real time) -> {out}"
    )


@app.command("config")
def config_command(
    kind: str = typer.Argument("map", help="map (for `graphslam map --config`) or robot (for `graphslam robot --config`)"),
) -> None:
    """Print every default as YAML that --config accepts back."""
    if kind == "map":
        typer.echo(dump_config(MapConfig()), nl=False)
    elif kind == "robot":
        from hardware.robot_config import RobotConfig

        typer.echo(dump_config(RobotConfig()), nl=False)
    else:
        fail(f"unknown configuration {kind!r}: use map or robot")


@eval_app.command("traj")
def eval_traj(
    reference: Path = typer.Argument(..., help="reference trajectory (TUM)"),
    estimate: Path = typer.Argument(..., help="estimated trajectory (TUM)"),
    max_dt: float = typer.Option(0.02, help="largest stamp difference of an associated pair [s]"),
) -> None:
    """ATE RMSE after SE(2) alignment and the mean relative-motion error (Kümmerle et al. 2009)."""
    try:
        ref, est = read_tum(reference), read_tum(estimate)
        ate = absolute_trajectory_error(ref, est, max_dt)
        rel = relative_motion_error(ref, est, max_dt)
    except USER_ERRORS as exc:
        fail(str(exc))
    typer.echo(f"pairs                 {ate.pairs}")
    typer.echo(f"ATE RMSE              {ate.rmse:.4f} m   (mean {ate.mean:.4f}, max {ate.max:.4f})")
    typer.echo(f"relative translation  {rel.translation_mean:.4f} m  ± {rel.translation_std:.4f}")
    typer.echo(f"relative rotation     {math.degrees(rel.rotation_mean):.3f} deg ± {math.degrees(rel.rotation_std):.3f}")


@eval_app.command("map")
def eval_map(
    reference: Path = typer.Argument(..., help="true map, map_server YAML (free 254 inside, walls 0), e.g. a sim run's truth.yaml"),
    estimate: Path = typer.Argument(..., help="estimated map, map_server YAML (a map.yaml or global_map.yaml)"),
) -> None:
    """Free-space coverage, free-cell precision and wall recall of a map against the true one."""
    from occupancy.map_image import MapImage
    from occupancy.metrics import score_map

    try:
        score = score_map(MapImage.load(estimate), MapImage.load(reference))
    except USER_ERRORS as exc:
        fail(str(exc))
    typer.echo(f"coverage              {score.coverage:.3f}   (true free cells the map marks free, of {score.true_free_cells})")
    typer.echo(f"free-cell precision   {score.free_precision:.3f}   (map free cells truly free, of {score.map_free_cells})")
    typer.echo(f"wall recall           {score.wall_recall:.3f}   (true wall cells within a cell of a map wall, of {score.true_wall_cells})")


@app.command("sim")
def sim_command(
    scenarios: list[str] = typer.Argument(..., help="built-in scenario (thesis-1 … thesis-6) or run-file YAML; several allowed"),
    seeds: str = typer.Option("1", help="seeds, e.g. 1-10 or 1,4,7"),
    workers: Optional[int] = typer.Option(
        None, min=1, help="parallel worker processes (runs are spread over them; default 1); with --executor ray and no --ray-address, the CPUs of the local Ray (default: all)",
    ),
    out: Path = typer.Option(Path("out"), "--out", "-o", help="output directory"),
    record: Optional[Path] = typer.Option(None, help="also record each run here: CARMEN logs and a ROS 2 bag (MCAP) for Foxglove / RViz, see docs/recordings.md"),
    odometry_only: bool = typer.Option(False, "--odometry-only", help="map at raw wheel-odometry poses instead of SLAM's"),
    set_: list[str] = typer.Option([], "--set", help="override a run-file key, e.g. faults.drop_probability=0.3"),
    sweep: list[str] = typer.Option(
        [], "--sweep", metavar="KEY=V1,V2,...", help="run every combination of these values of run-file keys (repeatable), e.g. protocol.threshold=2,4,8",
    ),
    force: bool = typer.Option(False, "--force", help="rerun the runs already done in --out (by default they are skipped)"),
    yes: bool = typer.Option(False, "--yes", help="start a grid of 100000 runs or more without asking"),
    executor: str = typer.Option("local", help="where the runs execute: local (this machine's processes) or ray (a Ray cluster)"),
    ray_address: Optional[str] = typer.Option(None, "--ray-address", help="the Ray cluster's head, HOST:6379 (default: start a local Ray)"),
    progress: bool = typer.Option(True, help="show a progress bar"),
    serve: Optional[str] = typer.Option(None, "--serve", metavar="[HOST:]PORT", help=SERVE_HELP + "; with --workers > 1 and several runs, progress only"),
    animate: bool = typer.Option(False, "--animate", help="also write figures/animation.gif per run: the robots moving, their global maps growing"),
    figures: bool = typer.Option(
        True, "--figures/--no-figures",
        help="write each run's figures/ (map figures, exchange timeline); --no-figures for large sweeps: the maps, trajectories, measures, tables and the sweep's figures are still written",
    ),
) -> None:
    """Simulate a swarm: maps, trajectories and protocol stats per robot, the thesis' tables, figures."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from sim.batch import EXECUTORS, BatchStopped, on_disk, parse_seeds, plan, run_batch
    from sim.sweep import CONFIRM_RUNS, check_sweeps, grid_size, parse_sweeps, sweep_jobs
    from sim.sweep_figures import write_sweep_figures
    from sim.tables import build_tables, markdown, write_tables

    try:
        if executor not in EXECUTORS:
            raise ValueError(f"--executor {executor!r}: use one of {', '.join(EXECUTORS)}")
        if ray_address is not None and executor != "ray":
            raise ValueError("--ray-address needs --executor ray")
        overrides = parse_overrides(set_)
        if odometry_only:
            overrides = deep_merge(overrides, {"swarm": {"pose_source": "odometry"}})
        sweeps, seed_list = parse_sweeps(sweep), parse_seeds(seeds)
        check_sweeps(scenarios, overrides, sweeps)
        size = grid_size(len(scenarios), len(seed_list), sweeps)
        if size >= CONFIRM_RUNS and not yes:
            if not sys.stdin.isatty():
                raise ValueError(f"{size} runs: pass --yes to start a grid this large")
            typer.confirm(f"Start {size} runs?", abort=True)
        jobs = sweep_jobs(scenarios, seed_list, overrides, sweeps)
        plans = plan(jobs)
        steps = [p.steps for p in plans]
        reused = 0 if force else sum(on_disk(j, p, out, record, animate, figures) is not None for j, p in zip(jobs, plans))
        done = [0] * len(jobs)
        show = progress and sys.stderr.isatty()
        bar = Progress(
            TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
            TimeElapsedColumn(), TimeRemainingColumn(), console=Console(stderr=True), disable=not show,
        )
        with bar, _serving(serve, f"graphslam sim {' '.join(scenarios)}") as view:
            task = bar.add_task(f"0/{len(jobs)} run(s)", total=sum(steps))

            def advance(i: int, n: int) -> None:
                bar.advance(task, n - done[i])
                done[i] = n
                finished = sum(d == total for d, total in zip(done, steps))
                bar.update(task, description=f"{finished}/{len(jobs)} run(s)")
                if view is not None:
                    view.set_progress(sum(done), sum(steps))

            measures = run_batch(
                jobs, out, workers or 1, record, advance, view=view, animate=animate, figures=figures,
                executor=executor, ray_address=ray_address, resume=not force, plans=plans,
            )
        rows = build_tables(measures)
        write_tables(rows, out)
        figures = write_sweep_figures(measures, [s.key for s in sweeps], out / "figures")
    except BatchStopped as exc:
        fail(str(exc), code=1)
    except KeyboardInterrupt:
        fail(f"interrupted: the finished runs in {out} are kept, rerun the command to resume", code=130)
    except USER_ERRORS as exc:
        fail(str(exc))
    typer.echo(markdown(rows), nl=False)
    ran = [m for m in measures if "error" not in m]
    wall = sum(m["wall_time_s"] for m in ran)
    figured = f", {len(figures)} sweep figure(s) in figures/" if figures else ""
    skipped = f" ({reused} already done in {out}, skipped; --force reruns them)" if reused else ""
    typer.echo(f"\n{len(measures)} run(s){skipped}, {wall:.1f} s of run time -> {out} (tables.md, tables.csv, tables.json{figured})")
    failed = [m for m in measures if "error" in m]
    for m in failed:
        label = f" {m['sweep']}" if m.get("sweep") else ""
        typer.echo(f"error: {m['scenario']}{label} seed {m['seed']} failed every attempt: {m['error']}", err=True)
    if failed:
        raise typer.Exit(code=1)


@app.command("swarm")
def swarm_command(
    logs: list[Path] = typer.Argument(..., help="one log per robot (CARMEN or bag), or one ROS 2 bag with /<robot>/scan and /<robot>/odom topics"),
    initial_poses: Optional[Path] = typer.Option(
        None, help="YAML mapping robot name -> [x, y, theta] (default: the recording's initial_poses.yaml, else all at 0,0,0)"
    ),
    scenario: Optional[str] = typer.Option(None, help="scenario (name or YAML): its robots' initial poses, settings and arena for line of sight"),
    out: Path = typer.Option(Path("out/swarm"), "--out", "-o", help="output directory"),
    camera_range: float = typer.Option(1.0, help="robots meet when their pose estimates are this close [m]"),
    progress: bool = typer.Option(True, help="show a progress line"),
    serve: Optional[str] = typer.Option(None, "--serve", metavar="[HOST:]PORT", help=SERVE_HELP),
) -> None:
    """Replay a multi-robot recording through the swarm protocol; robots meet within camera range."""
    from sim.replay import ReplayError, replay

    try:
        with _serving(serve, "graphslam swarm") as view:
            summary = replay(
                logs, out, initial_poses=initial_poses, scenario=scenario, camera_range=camera_range,
                progress=progress and sys.stderr.isatty(), warn=lambda text: typer.echo(f"warning: {text}", err=True),
                view=view,
            )
    except (ReplayError, *USER_ERRORS) as exc:
        fail(str(exc))
    for name, robot in summary["robots"].items():
        p = robot["protocol"]
        typer.echo(f"{name}: {robot['scans']} scans, maps sent {p['maps_sent']} received {p['received']} accepted {p['accepted']}")
    typer.echo(f"-> {out}")


@app.command("robot")
def robot_command(
    config: Path = typer.Option(..., "--config", "-c", help="robot YAML (see hardware/examples/robot.yaml)"),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="output directory (overrides output.directory)"),
    duration: Optional[float] = typer.Option(None, help="stop after this many seconds (default: until Ctrl-C / SIGTERM)"),
    no_camera: bool = typer.Option(False, "--no-camera", help="run without the camera: receive maps, never send"),
    serve: Optional[str] = typer.Option(None, "--serve", metavar="[HOST:]PORT", help=SERVE_HELP + ", drivers, scan rate"),
) -> None:
    """Run one robot of the swarm: drivers, random walk, online SLAM, map exchange over Zenoh."""
    from hardware.robot_config import RobotConfig
    from hardware.runtime import RobotFatalError, RobotRuntimeError, run_robot

    try:
        overrides: dict = {}
        if out is not None:
            overrides["output"] = {"directory": str(out)}
        if no_camera:
            overrides["camera"] = {"mode": "never"}
        cfg = load_config(RobotConfig, config, overrides)
        with _serving(serve, f"graphslam robot {cfg.robot.id}") as view:
            summary = run_robot(cfg, duration, view=view)
    except RobotFatalError as exc:  # the files hold the last good save; a supervisor restarts the robot
        fail(f"robot stopped: {exc}", code=1)
    except (RobotRuntimeError, *USER_ERRORS) as exc:
        fail(str(exc))
    agent = summary["agent"]
    typer.echo(
        f"robot {summary['robot_id']}: {summary['runtime']['scans']} scans, {summary['slam']['keyframes']} keyframes, "
        f"maps sent {agent['maps_sent']} received {agent['received']} accepted {agent['accepted']} "
        f"-> {cfg.output.directory}"
    )
