"""``escp-drake``: the command line (``python -m escp_drake`` too)."""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from .benchmark.instances import ROBOT_KINDS

SCENE_DEMOS = ("manipulator", "spacecraft", "unicycle")
PLANT_DEMOS = ("acrobot", "cart-pole", "pendulum")  # Drake's shipped models (robots/drake_models.py)
SCHEME_NAMES = {"midpoint": "midpoint rule", "trapezoidal": "trapezoidal rule", "gauss2": "two-stage Gauss step"}


def _build(example: str, seed: int, scene: str | None):
    """(problem, robot model or None) of a demo."""
    if example == "manipulator":
        from .robots.arm import arm_problem

        return arm_problem(scene=scene or "table_shelves", seed=seed)
    if example == "spacecraft":
        from .robots.spacecraft import spacecraft_problem

        return spacecraft_problem(scene=scene or "iss_module", seed=seed)
    if example == "unicycle":
        from .robots.unicycle import unicycle_scene_problem

        return unicycle_scene_problem(scene=scene or "unicycle_field", seed=seed)
    if example in PLANT_DEMOS:
        from .robots.drake_models import example_problem

        return example_problem(example, seed=seed)
    from .examples import EXAMPLES

    return EXAMPLES[example](seed=seed), None


def _try_write(folder) -> str:
    """'' when a file can be made in ``folder``, else why not (tried, not asked of os.access, which
    says yes to root on any file system, read-only or not)."""
    import tempfile

    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".escp_write_check"):
            pass
    except OSError as exc:
        return f"folder {str(folder)!r} is not writable ({exc.strerror or exc})"
    return ""


def _unwritable(path: str, is_dir: bool) -> str:
    """Why ``path`` cannot be written as a file (or made as a folder), '' when it can; nothing is left
    behind by the check."""
    from pathlib import Path

    p = Path(path)
    if is_dir:
        if p.exists() and not p.is_dir():
            return "exists and is not a folder"
        parent = p
        while not parent.exists():
            parent = parent.parent
        if not parent.is_dir():
            return f"{str(parent)!r} is not a folder"
        return _try_write(parent)
    if p.is_dir():
        return "is a folder"
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.exists():
        return f"folder {str(parent)!r} does not exist"
    if not parent.is_dir():
        return f"{str(parent)!r} is not a folder"
    if p.exists():
        try:
            with open(p, "a"):
                pass
        except OSError as exc:
            return f"cannot be written ({exc.strerror or exc})"
        return ""
    return _try_write(parent)


def _seed_refused(seed: int) -> bool:
    """True, with the error printed, for a seed numpy's generators refuse."""
    if seed < 0:
        print(f"error: --seed must be >= 0, got {seed}", file=sys.stderr)
        return True
    return False


def _demo(args: argparse.Namespace) -> int:
    from . import EscpParameters, NewtonParameters, ShootingParameters, solve
    from .scp.parameters import ConvexSolverParameters, GustoParameters
    from .examples import EXAMPLES

    names = list(SCENE_DEMOS) + list(PLANT_DEMOS) + sorted(EXAMPLES)
    if args.example not in names:
        print(f"unknown example {args.example!r}; choose one of {names}", file=sys.stderr)
        return 2
    if _seed_refused(args.seed):
        return 2
    if args.scene is not None and args.example not in SCENE_DEMOS:
        print(f"--scene applies to {SCENE_DEMOS} only", file=sys.stderr)
        return 2
    if (args.meshcat or args.html) and args.example not in SCENE_DEMOS + PLANT_DEMOS:
        print(f"--meshcat and --html apply to {SCENE_DEMOS + PLANT_DEMOS} only", file=sys.stderr)
        return 2
    # the output paths are checked before any work, so that a solve is never lost to them
    for option, path, is_dir in (("--html", args.html, False), ("--plots", args.plots, True)):
        why = _unwritable(path, is_dir) if path else ""
        if why:
            print(f"error: {option} {path!r}: {why}", file=sys.stderr)
            return 2
    try:
        t0 = time.perf_counter()
        problem, robot = _build(args.example, args.seed, args.scene)
        t_build = time.perf_counter() - t0
        # --shooting finishes by the PMP shooting of Section IV instead of the KKT Newton finish;
        # OSQP solves QPs only: its trust region is the quadratic one
        params = EscpParameters(
            gusto=GustoParameters(trust_region="quadratic" if args.solver == "osqp" else "penalty"),
            convex=ConvexSolverParameters(name=args.solver),
            finishes=(ShootingParameters(),) if args.shooting else (NewtonParameters(),),
            verbose=args.verbose,
        )
        from .scp.escp_solver import EscpSolver

        EscpSolver(problem, params)  # every remaining input error (a solver that cannot take U) before the solve
    except (ValueError, RuntimeError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    result = solve(problem, params)
    return _report(
        args, args.example, problem, result, robot, t_build, "torque" if args.example in PLANT_DEMOS else None
    )


def _report(args, label: str, problem, result, robot, t_build: float, plant_mode) -> int:
    """Print the solve's summary and its validation (on the plant itself for a plant model, in
    ``plant_mode``), and write or serve what was asked; 0 when it converged and validated."""
    from .robots.collision import SignedDistancePenalty

    scene = f", scene {robot.scene.name}" if getattr(robot, "scene", None) is not None else ""
    print(
        f"example           {label} ({problem.system.name}, N = {problem.system.state_dim}, "
        f"m = {problem.system.control_dim}, {problem.num_knots} knots, T = {problem.horizon:g} s, "
        f"{SCHEME_NAMES.get(problem.discretization, problem.discretization)}{scene}, seed {args.seed})"
    )
    print(result.summary())
    distances = [p for p in problem.penalties if isinstance(p, SignedDistancePenalty)]
    if distances:
        print(
            f"min signed dist   {distances[0].min_distance(result.states):.4f} m at the knots "
            f"(initial guess: {distances[0].min_distance(problem.initial_guess[0]):.4f} m)"
            if problem.initial_guess is not None
            else f"min signed dist   {distances[0].min_distance(result.states):.4f} m at the knots"
        )
    print(f"solve time        {result.wall_time:.3f} s (building the problem: {t_build:.3f} s)")

    meshcat = None
    if args.meshcat or args.html:
        from .sim.visualization import animate_in_meshcat

        meshcat, display_report = animate_in_meshcat(problem, result, robot)
    try:
        if plant_mode is not None:
            from .sim.plant_validation import validate_on_plant

            report = validate_on_plant(
                problem, result, robot, plant_mode, wrench_body=getattr(args, "wrench_body", None)
            )
            print("on the plant itself (its own dynamics, not the embedded equations):")
        elif meshcat is not None:
            report = display_report
        else:
            from .sim.validation import validate

            report = validate(problem, result, robot)
    except (ValueError, RuntimeError) as exc:
        # a replay that leaves the finite numbers (a diverged answer's controls) is a failed validation
        print(f"validation        FAILED: the replay could not run ({str(exc).strip().splitlines()[0]})")
        return 1
    print(report.summary())
    if args.plots:
        from .sim.visualization import write_plots

        for path in write_plots(result, args.plots, name=label, system=problem.system):
            print(f"wrote             {path}")
    _publish(args, meshcat)
    return 0 if result.converged and report.passed else 1


def _print_replans(s: dict) -> None:
    """The replan statistics of a closed loop (control/planner.py: replan_statistics)."""
    p50 = "n/a" if s["p50"] is None else f"{s['p50'] * 1e3:.0f} ms"
    p99 = "n/a" if s["p99"] is None else f"{s['p99'] * 1e3:.0f} ms"
    print(f"replans           {s['replans']} (cold {s['cold_time'] * 1e3:.0f} ms; warm p50 {p50}, p99 {p99})")
    print(f"fallbacks         {s['fallbacks']}")


def _publish(args, meshcat) -> None:
    """--html: the page written (it opens offline); --meshcat: the animation served until Ctrl-C."""
    if args.html:
        from .sim.visualization import write_static_html

        print(f"wrote             {write_static_html(meshcat, args.html)} (opens offline)")
    if args.meshcat:
        print(f"meshcat           {meshcat.web_url()}  (serving the animation; Ctrl-C to stop)", flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass


def _floats(text: str | None, name: str):
    if text is None:
        return None
    try:
        values = np.array([float(v) for v in text.replace(",", " ").split()])
    except ValueError:
        raise ValueError(f"{name} must be numbers separated by commas or spaces, got {text!r}") from None
    if not np.isfinite(values).all():
        i = int(np.flatnonzero(~np.isfinite(values))[0])
        raise ValueError(f"{name}[{i}] = {values[i]} is not finite (got {text!r})")
    return values


def _floating_hint(model) -> str:
    """For a plant whose base floats (a model file with no joint to the world): which body to weld."""
    floating = [b for b in model.embedding.blocks if b.kind == "quaternion_floating"]
    if not floating:
        return ""
    plant = model.plant
    body = plant.get_joint(plant.GetJointByName(floating[0].name).index()).child_body().name()
    return (
        f", 7 of them the free base {body!r} (its joint {floating[0].name!r}: the file fixes it to nothing); "
        f"to plan the arm on a fixed base give --weld-base {body}"
    )


def _plan(args: argparse.Namespace) -> int:
    """``escp-drake plan MODEL``: any model file, planned from --start-q to --goal-q."""
    from . import solve
    from .robots.plant_problem import plant_problem
    from .robots.plant_system import load_plant

    for option, path, is_dir in (("--html", args.html, False), ("--plots", args.plots, True)):
        why = _unwritable(path, is_dir) if path else ""
        if why:
            print(f"error: {option} {path!r}: {why}", file=sys.stderr)
            return 2
    if args.bounds is not None and not (np.isfinite(args.bounds) and args.bounds > 0):
        print(f"error: --bounds must be finite and > 0, got {args.bounds!r}", file=sys.stderr)
        return 2
    if not (np.isfinite(args.margin) and args.margin >= 0):
        print(f"error: --margin must be finite and >= 0 (metres), got {args.margin!r}", file=sys.stderr)
        return 2
    try:
        packages = {}
        for item in args.package_path or []:
            name, sep, folder = item.partition("=")
            if not sep or not name or not folder:
                raise ValueError(f"--package-path must be NAME=DIR, got {item!r}")
            packages[name] = folder
        t0 = time.perf_counter()
        model = load_plant(
            args.model,
            packages,
            scene=args.scene,
            weld_base=args.weld_base,
            srdf=args.srdf,
            auto_filter=args.auto_filter,
            margin=args.margin,
            gravity=_floats(args.gravity, "--gravity"),
        )
        if model.filters:
            pairs = ", ".join(f"{a}/{b}" for a, b in model.filters)
            print(f"collision filters {len(model.filters)} link pairs never checked: {pairs}")
        nq = model.embedding.num_positions
        start = _floats(args.start_q, "--start-q")
        goal = _floats(args.goal_q, "--goal-q")
        constraints = []
        if (args.goal_frame is None) != (args.goal_position is None):
            raise ValueError("--goal-frame and --goal-position go together (a frame of the plant at x,y,z)")
        if args.goal_frame is not None:
            from .robots.task_space import frame_constraint

            position = _floats(args.goal_position, "--goal-position")
            if position.shape != (3,):
                raise ValueError(f"--goal-position must be x,y,z, got {args.goal_position!r}")
            emb = model.embedding
            state_dim = None if args.mode == "kinematic" else emb.position_dim + model.plant.num_velocities()
            try:
                goal_row = frame_constraint(model, args.goal_frame, args.horizon, position, state_dim=state_dim)
            except ValueError as exc:
                where = f"--goal-frame {args.goal_frame} --goal-position {args.goal_position}"
                raise ValueError(f"{where}: {exc}") from None
            constraints.append(goal_row)
        if goal is None and not constraints:
            raise ValueError(
                f"--goal-q is needed (or --goal-frame with --goal-position): {nq} positions of the plant "
                f"({', '.join(_position_names(model))})"
            )
        start = model.plant.GetDefaultPositions() if start is None else start
        for option, q in (("--start-q", start), ("--goal-q", goal)):
            if q is not None and q.shape != (nq,):
                raise ValueError(f"{option} has {q.size} values; the plant has {nq} positions{_floating_hint(model)}")
        bounds = args.bounds
        problem = plant_problem(
            model,
            args.mode,
            start,
            goal,
            args.horizon,
            args.knots,
            bounds=bounds,
            discretization=args.discretization,
            margin=args.margin,
            constraints=constraints or None,
            initialization=args.init,
            wrench_body=args.wrench_body,
        )
        if problem.initial_guess is not None:
            print(
                "guess: a route from OMPL's RRT-Connect (the straight line is not clear)"
                if args.init == "auto"
                else "guess: a route from OMPL's RRT-Connect"
            )
        t_build = time.perf_counter() - t0
    except (ValueError, RuntimeError, OSError) as exc:
        print(f"error: {_as_flags(str(exc))}", file=sys.stderr)
        return 2
    from . import EscpParameters

    try:
        result = solve(problem, EscpParameters(verbose=args.verbose))
    except (ValueError, RuntimeError) as exc:  # the guess cannot start a solve (e.g. a Gauss step too long there)
        print(f"error: {exc}", file=sys.stderr)
        return 2
    args.seed = 0
    return _report(args, args.model, problem, result, model, t_build, args.mode)


# the push is disturbance x 5 % of the flyer's force and torque bounds: past 20 it exceeds them, no
# controller holds the flyer and the simulation's steps shrink without end
MAX_DISTURBANCE = 20.0


def _progress_every(seconds: float):
    """progress(t, t_end): a line on stderr at most every ``seconds`` of wall time, for long runs."""
    last = [time.perf_counter()]

    def progress(t: float, end: float) -> None:
        now = time.perf_counter()
        if now - last[0] >= seconds:
            last[0] = now
            print(f"  simulated {t:.1f} of {end:.1f} s", file=sys.stderr, flush=True)

    return progress


def _mpc(args: argparse.Namespace) -> int:
    """``escp-drake mpc spacecraft|unicycle``: the planner in closed loop (the flyer around Drake's own
    floating body, pushed; the unicycle past a moving disc)."""
    if _seed_refused(args.seed):
        return 2
    if args.disturbance is not None and args.robot != "spacecraft":
        print(f"error: --disturbance pushes the flyer (mpc spacecraft) only, not the {args.robot}", file=sys.stderr)
        return 2
    args.disturbance = 1.0 if args.disturbance is None else args.disturbance
    if args.robot in ("manipulator", "unicycle") and (args.meshcat or args.html):
        print(f"error: --meshcat and --html: the {args.robot}'s loop has no display yet", file=sys.stderr)
        return 2
    if args.robot == "manipulator":
        from .control.arm_loop import arm_closed_loop

        r = arm_closed_loop(seed=args.seed)
        s = r.statistics
        print(f"closed loop       manipulator with a ball crossing its path, seed {args.seed}")
        print(f"goal reached      {'yes' if r.reached else 'NO'} (max joint error {r.goal_error:.4f} rad)")
        print(f"min clearance     {r.min_clearance:.4f} m from the ball, {r.min_scene_distance:.4f} m from the scene")
        _print_replans(s)
        return 0 if r.success else 1
    why = _unwritable(args.html, False) if args.html else ""
    if why:
        print(f"error: --html {args.html!r}: {why}", file=sys.stderr)
        return 2
    if not (np.isfinite(args.disturbance) and 0 <= args.disturbance <= MAX_DISTURBANCE):
        print(
            f"error: --disturbance must be in [0, {MAX_DISTURBANCE:g}] (at {MAX_DISTURBANCE:g} the push is the "
            f"flyer's whole force and torque bound), got {args.disturbance!r}",
            file=sys.stderr,
        )
        return 2
    if args.robot == "unicycle":
        from .control.moving_discs import unicycle_closed_loop

        r = unicycle_closed_loop(seed=args.seed)
        s = r.statistics
        print(f"closed loop       unicycle past a moving disc, seed {args.seed}")
        print(
            f"goal reached      {'yes' if r.reached else 'NO'} (position {r.position_error:.3f} m, heading "
            f"{np.rad2deg(r.heading_error):.2f} deg)"
        )
        print(f"min clearance     {r.min_clearance:.4f} m from the disc along the simulation")
        _print_replans(s)
        return 0 if r.success else 1
    from .control.spacecraft_loop import spacecraft_closed_loop

    meshcat = None
    if args.meshcat or args.html:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
    r = spacecraft_closed_loop(
        seed=args.seed, disturbance=args.disturbance, meshcat=meshcat, progress=_progress_every(10.0)
    )
    s = r.statistics
    print(f"closed loop       spacecraft, seed {args.seed}, disturbance x{args.disturbance:g}")
    print(
        f"goal reached      {'yes' if r.reached else 'NO'} (position {r.position_error:.3f} m, attitude "
        f"{np.rad2deg(r.attitude_error):.2f} deg, speed {r.speed:.3f} m/s)"
    )
    print(f"min signed dist   {r.min_signed_distance:.4f} m along the simulation")
    _print_replans(s)
    print(f"wall time         {r.wall_time:.1f} s")
    _publish(args, meshcat)
    return 0 if r.success else 1


def _position_names(model) -> list[str]:
    names = []
    for b in model.embedding.blocks:
        names += [b.name] if b.q_size == 1 else [f"{b.name}[{i}]" for i in range(b.q_size)]
    return names


def _bench(args: argparse.Namespace) -> int:
    from .benchmark import METHODS

    methods = (
        list(METHODS) if args.methods in (None, "all") else [m.strip() for m in args.methods.split(",") if m.strip()]
    )
    if args.robot == "mbm" and args.methods in (None, "all"):
        methods = ["escp"]  # the peers need a robot's own instance fields
    command = "escp-drake " + " ".join(sys.argv[1:]) if sys.argv[0].endswith("escp-drake") else "escp-drake bench ..."
    why = _bench_arguments(args, methods)
    if why:
        print(f"error: {why}", file=sys.stderr)
        return 2
    from .benchmark.run_folder import prepare_output

    cores = os.cpu_count() or 1
    if args.ray is None:
        args.jobs = 1 if args.jobs is None else args.jobs
        if args.jobs > cores:
            # more trial processes than cores only share them: every trial's wall time would grow
            print(f"note: --jobs {args.jobs} is more than the {cores} cores here: running {cores} at a time")
            args.jobs = cores

    runner = None
    if args.ray is not None:  # connected first: a wrong address leaves no output folder behind
        from .benchmark.ray_runner import RayTrials

        try:
            runner = RayTrials(args.ray)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        cpus = runner.cpus()
        args.jobs = cpus if args.jobs is None else args.jobs
        print(f"ray: {args.ray}, {cpus} CPUs, {args.jobs} trials at a time")
    settings = {
        "robot": args.robot,
        "seed": args.seed,
        "scene": args.scene,
        "time_limit": args.time_limit,
        "max_iterations": args.max_iterations,
        "init": args.init,
    }
    if args.mbm is not None:
        settings.update(problems=args.mbm.problems, model=args.mbm.model, srdf=args.mbm.srdf)
    try:
        try:
            stream, done, lock = prepare_output(args.out, settings, resume=args.resume, overwrite=args.overwrite)
        except (ValueError, OSError) as exc:
            print(f"error: --out {args.out!r}: {exc}", file=sys.stderr)
            return 2
        try:
            return _bench_run(args, methods, command, stream, done, runner)
        finally:
            lock.release()
    finally:
        if runner is not None:
            runner.close()


def _terminate(signum, frame):
    # SIGTERM (a batch scheduler, ``timeout``) stops the run as SIGINT does: the finished trials kept
    raise _Terminated()


class _Terminated(KeyboardInterrupt):
    pass


def _bench_run(args: argparse.Namespace, methods: list, command: str, stream, done: list, runner=None) -> int:
    import resource
    import signal

    from .benchmark import run_benchmark, summarize
    from .benchmark.harness import Interrupted, WriteFailed, summary_markdown, write_outputs

    interrupted, exit_code = False, 0
    previous = signal.signal(signal.SIGTERM, _terminate)
    # past a file-size limit (ulimit -f) a write then fails with EFBIG instead of killing the run unrecorded
    previous_xfsz = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    try:
        records = run_benchmark(
            args.robot,
            args.trials,
            args.seed,
            methods,
            jobs=args.jobs,
            scene=args.scene,
            time_limit=args.time_limit,
            max_iterations=args.max_iterations,
            init=args.init,
            stream=stream,
            done=done,
            runner=runner,
            mbm=args.mbm,
        )
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except WriteFailed as exc:
        print(
            f"error: --out {args.out!r}: {exc}; the run stopped, {len(exc.records)} trials had finished",
            file=sys.stderr,
        )
        return 2
    except Interrupted as exc:
        records, interrupted = exc.records, True
        exit_code = 143 if isinstance(exc.__context__, _Terminated) else 130
        print(
            f"interrupted: {len(records)} finished trials kept in {stream}; the summary is of those "
            f"(continue with --resume)",
            file=sys.stderr,
        )
    finally:
        signal.signal(signal.SIGTERM, previous)
        signal.signal(signal.SIGXFSZ, previous_xfsz)
    summary = summarize(records, methods)
    peak = max(
        resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    )
    summary["peak_memory_mib"] = peak / 1024.0
    try:
        paths = write_outputs(records, summary, args.out, args.robot, command)
    except OSError as exc:
        print(f"error: --out {args.out!r}: writing the summary failed: {exc}", file=sys.stderr)
        return 2
    for path in paths:
        print(f"wrote {path}")
    print(summary_markdown(summary, args.robot, command))
    print(f"peak memory (largest process): {peak / 1024.0:.0f} MiB")
    return exit_code if interrupted else 0


MAX_TRIAL_TIME = 86400.0  # s: the harness's deadlines are times on the clock, past this they overflow


def _bench_arguments(args: argparse.Namespace, methods: list) -> str:
    """What is wrong with the bench's arguments, '' when nothing: all checked before the first trial."""
    if not methods:
        return f"--methods {args.methods!r} names no method"
    twice = sorted({m for m in methods if methods.count(m) > 1})
    if twice:
        return f"--methods names {', '.join(twice)} more than once"
    if args.trials < 1:
        return f"--trials must be >= 1, got {args.trials}"
    if args.seed < 0:
        return f"--seed must be >= 0 (instance seeds are 1000 S + i), got {args.seed}"
    if args.jobs is not None and args.jobs < 1:
        return f"--jobs must be >= 1, got {args.jobs}"
    if args.ray is not None and not args.ray.strip():
        return "--ray needs an address: HOST:PORT of a head node, 'auto', or 'local'"
    if not (np.isfinite(args.time_limit) and 0 < args.time_limit <= MAX_TRIAL_TIME):
        return f"--time-limit must be > 0 and at most {MAX_TRIAL_TIME:g} seconds (a day), got {args.time_limit}"
    if args.max_iterations < 1:
        return f"--max-iterations must be >= 1, got {args.max_iterations}"
    args.mbm = None
    if args.robot == "mbm":
        if args.problems is None:
            return "bench mbm needs --problems DIR (MotionBenchMaker scene folders)"
        if args.scene is not None:
            return "--scene: MBM problems bring their own scenes"
        if args.methods not in (None, "all") and set(methods) - {"escp"}:
            return f"--methods: MBM problems are solved by escp only, not {sorted(set(methods) - {'escp'})}"
        from .benchmark.mbm import check_problems, default_source

        try:
            args.mbm = default_source(args.problems, args.model, args.srdf)
            check_problems(args.mbm, args.trials)
        except ValueError as exc:
            return str(exc)
    elif args.problems is not None or args.model is not None or args.srdf is not None:
        return "--problems, --model and --srdf are for bench mbm only"
    if args.scene is not None:
        from .robots.scene import load_scene

        try:
            load_scene(args.scene)
        except (ValueError, OSError) as exc:
            return f"--scene: {exc}"
    return ""  # --out is made and checked by prepare_output, before the first trial too


LIST_OPTIONS = ("--start-q", "--goal-q", "--goal-position", "--gravity")


def _joined_negative_lists(argv: list[str]) -> list[str]:
    """``--goal-q -1,0`` as ``--goal-q=-1,0``: argparse takes a value starting with '-' that is not a
    plain number for an option of its own."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        if argv[i] in LIST_OPTIONS and i + 1 < len(argv) and argv[i + 1].startswith("-") and "," in argv[i + 1]:
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
            continue
        out.append(argv[i])
        i += 1
    return out


# the plan command's flags for the library's argument names, so that an error names what the user typed
FLAG_NAMES = {
    "start_q": "--start-q",
    "goal_q": "--goal-q",
    "velocity_bounds": "--bounds",
    "effort_bounds": "--bounds",
    "wrench_body": "--wrench-body",
    "gravity": "--gravity",
}


def _as_flags(message: str) -> str:
    import re

    message = re.sub(
        r"give (velocity|effort)_bounds = \(lower, upper\) explicitly",
        lambda m: f"give --bounds B (|{'v' if m.group(1) == 'velocity' else 'effort'}| <= B)",
        message,
    )
    # a name already written as its flag (--gravity) is left as it is
    return re.sub(r"(?<![-\w])(" + "|".join(FLAG_NAMES) + r")\b(?!-)", lambda m: FLAG_NAMES[m.group(1)], message)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="escp-drake", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="solve a built-in problem and print a summary")
    demo.add_argument(
        "example",
        nargs="?",
        default="manipulator",
        help="manipulator (default), spacecraft, unicycle, acrobot, cart-pole, pendulum (swing-ups of Drake's "
        "models), torus, attitude or double-integrator",
    )
    demo.add_argument("--seed", type=int, default=1, help="instance seed (default 1)")
    demo.add_argument("--scene", default=None, help="scene name in escp_drake/data/scenes or path to a scene JSON file")
    demo.add_argument(
        "--solver",
        default="clarabel",
        choices=["clarabel", "osqp"],
        help="clarabel (default), or osqp (QPs only: the quadratic trust region, which may need more "
        "iterations than are given, and only for a control set without Euclidean balls: "
        "manipulator, unicycle, torus, double-integrator)",
    )
    demo.add_argument("--verbose", "-v", action="store_true", help="one line per SCP iteration")
    demo.add_argument(
        "--shooting",
        action="store_true",
        help="let the shooting method of Section IV finish the solve once SCP's steps are small",
    )
    demo.add_argument("--meshcat", action="store_true", help="show the animation in Meshcat and serve until Ctrl-C")
    demo.add_argument("--html", metavar="PATH", help="write the animation as one self-contained HTML page")
    demo.add_argument("--plots", metavar="DIR", help="write convergence.png and trajectory.png")
    plan = sub.add_parser("plan", help="plan for any model file (URDF, SDFormat, MJCF, .dmd.yaml) in joint space")
    plan.add_argument("model", help="the model file")
    plan.add_argument("--package-path", action="append", metavar="NAME=DIR", help="a package:// folder (repeatable)")
    plan.add_argument("--scene", default=None, help="an escp_drake scene (name or JSON path) of obstacles to add")
    plan.add_argument("--weld-base", default=None, metavar="BODY", help="weld this body to the world")
    plan.add_argument(
        "--mode",
        choices=["kinematic", "torque", "wrench"],
        default="kinematic",
        help="the controls: joint velocities, actuator efforts, or the spatial force on --wrench-body",
    )
    plan.add_argument(
        "--wrench-body", metavar="BODY", default=None, help="wrench mode: the floating body the force acts on"
    )
    plan.add_argument(
        "--gravity", metavar="X,Y,Z", default=None, help="the gravity vector (m/s^2), e.g. 0,0,0 for a flyer in orbit"
    )
    plan.add_argument("--start-q", default=None, help="the plant's positions at t = 0 (default: its default positions)")
    plan.add_argument("--goal-q", default=None, help="the plant's positions at t = T")
    plan.add_argument("--horizon", type=float, default=5.0, help="T in seconds")
    plan.add_argument("--knots", type=int, default=50)
    plan.add_argument(
        "--bounds", type=float, default=None, help="|v| (kinematic) or |effort| (torque) bound; default the model's"
    )
    plan.add_argument("--discretization", choices=["midpoint", "trapezoidal", "gauss2"], default="gauss2")
    plan.add_argument("--margin", type=float, default=0.02, help="clearance kept from obstacles and between links (m)")
    plan.add_argument("--srdf", metavar="FILE", help="an SRDF whose disable_collisions pairs are never checked")
    plan.add_argument("--goal-frame", metavar="FRAME", help="a frame (or body) of the plant to put at --goal-position")
    plan.add_argument("--goal-position", metavar="X,Y,Z", help="where --goal-frame is at T (world, metres)")
    plan.add_argument(
        "--auto-filter",
        action="store_true",
        help="never check link pairs closer than --margin in 95 %% of sampled configurations (MoveIt's 'always')",
    )
    plan.add_argument(
        "--init",
        choices=["auto", "plan", "straight"],
        default="auto",
        help="the guess: a route from OMPL's RRT-Connect (plan), the straight line, or auto (default): "
        "the route only where the straight line is not clear",
    )
    plan.add_argument("--verbose", "-v", action="store_true")
    plan.add_argument("--meshcat", action="store_true")
    plan.add_argument("--html", metavar="PATH")
    plan.add_argument("--plots", metavar="DIR")
    mpc = sub.add_parser("mpc", help="the planner in closed loop around a simulated plant")
    mpc.add_argument("robot", choices=["spacecraft", "manipulator", "unicycle"])
    mpc.add_argument("--seed", type=int, default=1)
    mpc.add_argument(
        "--disturbance",
        type=float,
        default=None,
        help="the flyer's push: 1 (the default) is 5 %% of its control bounds (at most 20)",
    )
    mpc.add_argument("--meshcat", action="store_true")
    mpc.add_argument("--html", metavar="PATH")
    bench = sub.add_parser("bench", help="compare methods on seeded instances (the paper's Table I)")
    bench.add_argument("robot", choices=list(ROBOT_KINDS) + ["mbm"], help="a robot, or mbm with --problems")
    bench.add_argument(
        "--problems",
        metavar="DIR",
        default=None,
        help="mbm: MotionBenchMaker scene folders (sceneNNNN.yaml, requestNNNN.yaml); --trials per scene",
    )
    bench.add_argument("--model", default=None, help="mbm: the Panda's URDF (default: panda_spherized.urdf beside DIR)")
    bench.add_argument("--srdf", default=None, help="mbm: its SRDF (default: panda.srdf beside DIR)")
    bench.add_argument("--trials", type=int, default=50)
    bench.add_argument("--seed", type=int, default=0)
    bench.add_argument("--methods", default="all", help="comma-separated, or 'all'")
    bench.add_argument(
        "--jobs",
        type=int,
        default=None,
        help="trials at a time (results do not depend on it): 1 by default, the cluster's CPUs with --ray",
    )
    bench.add_argument(
        "--ray",
        metavar="ADDRESS",
        default=None,
        help="run the trials as Ray tasks on a cluster: HOST:PORT of its head, 'auto' for the one this "
        "machine belongs to, or 'local' for a private one (needs the extra [cluster])",
    )
    bench.add_argument("--scene", default=None, help="scene name or JSON path")
    bench.add_argument("--time-limit", type=float, default=60.0, help="per-trial wall-time limit (s)")
    bench.add_argument("--max-iterations", type=int, default=100)
    bench.add_argument(
        "--out",
        default="bench_out",
        help="output folder: created and checked before the first "
        "trial; each finished trial is appended to OUT/results.jsonl at once",
    )
    bench.add_argument(
        "--resume", action="store_true", help="continue the run in OUT (same settings), skipping its finished trials"
    )
    bench.add_argument("--overwrite", action="store_true", help="replace the results already in OUT")
    bench.add_argument(
        "--init",
        choices=["roadmap", "plan", "straight"],
        default=None,
        help="the initial guess of every method: the robot's default (roadmap for the arm and the "
        "flyer, the straight line for the unicycle), OMPL's RRT-Connect (plan), or the straight line",
    )
    args = parser.parse_args(_joined_negative_lists(sys.argv[1:] if argv is None else list(argv)))
    np.set_printoptions(precision=4)
    if args.command == "demo":
        return _demo(args)
    if args.command == "bench":
        return _bench(args)
    if args.command == "plan":
        return _plan(args)
    if args.command == "mpc":
        try:
            return _mpc(args)
        except KeyboardInterrupt:
            print("interrupted: the closed loop was stopped before its end", file=sys.stderr)
            return 130
    return 2


if __name__ == "__main__":
    sys.exit(main())
