"""``omnictrl demo``: every section of the demo, each run as a user would with the verbs."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

from .. import validation as V
from ..params import RobotParams
from ._common import reference_from_args, robot_from_args
from .closed_loop import DEFAULT_SENSORS, disturbances_from_args, obstacle_options, plant_from_args, whole_periods

#: Runs one verb's command line and returns its exit code (``omnictrl.cli.main``).
Run = Callable[[list[str]], int]


def _demo_result(argv: list[str], path: Path, parse: Callable[[list[str]], argparse.Namespace]) -> int:
    """Save the result of the plan or mpc command ``argv`` as a result .npz (the verbs write
    CSV, JSON and figures; an animation needs the whole result), with exactly its settings
    (``parse``: the command line's parser, which registers this verb)."""
    args = parse(argv)
    robot = robot_from_args(args)
    if args.command == "plan":
        from ..planning import Planner, PlanProblem

        problem = PlanProblem(
            start=args.start, goal=args.goal, objective=args.objective, T=args.T, N=args.N, obstacles=tuple(args.obstacle or ()),
            margin=args.margin, robot_radius=args.robot_radius, waypoints=tuple(args.waypoint or ()), fixed_heading=args.fixed_heading,
        )
        Planner(robot, problem, method=args.method, solver=args.solver).solve().to_npz(path)
    else:
        from ..closedloop import closed_loop
        from ..mpc import NMPC, MPCOptions

        ref = reference_from_args(args, robot)
        obstacles, okw = obstacle_options(args)
        ctrl = NMPC(robot, horizon=args.horizon, dt=args.dt, backend=args.backend, options=MPCOptions(offset_free=args.offset_free, **okw))
        T = whole_periods(args.T if args.T is not None else ref.duration, args.dt)
        closed_loop(plant_from_args(args, robot), ctrl, ref, T, disturbances=disturbances_from_args(args), obstacles=obstacles or None,
                    name=f"NMPC {args.backend}, plant mass and Iz x{1 + args.mismatch:g}").to_npz(path)
    return 0


def _demo_export(out: Path, main: Run) -> int:
    """The demo's deployment section: ``export`` the RTI NMPC, then run the built harness (the
    C step in closed loop: compute time, tracking, heap allocations after init)."""
    import subprocess

    from ..codegen import find_compiler

    cc, why = find_compiler()
    if cc is None:
        print(f"skipped: {why} (export_c needs one to build the library)")
        return 0
    rc = main(["export", "--controller", "rti", "--out", str(out)])
    if rc:
        return rc
    r = subprocess.run([str(out / "harness"), str(out / "reference.txt"), str(out / "torques.csv")], capture_output=True, text=True, timeout=300)
    vals = dict(line.split(maxsplit=1) for line in r.stdout.splitlines() if " " in line)
    print(f"harness: {vals.get('samples', '?')} samples, C step median {vals.get('step_us_median', '?')} us (p99 {vals.get('step_us_p99', '?')}, "
          f"max {vals.get('step_us_max', '?')}), position RMSE {vals.get('position_rmse_m', '?')} m, "
          f"heap allocations after init {vals.get('heap_allocations_after_init', '?')}")
    if r.returncode != 0:
        print(f"the harness failed (exit {r.returncode}): {r.stderr.strip() or r.stdout.strip()}")
        return 1
    return 0


def _demo_identification(out: Path, main: Run) -> int:
    """The demo's identification section: excite, log on MujocoPlant, identify (with a
    validation run), as a user would with the verbs; skipped with one line without mujoco."""
    try:
        import mujoco  # noqa: F401
    except ImportError as exc:
        print(f"skipped: mujoco is not importable ({exc}); it is the optional extra omnictrl[mujoco]")
        return 0
    from ..plants import MujocoPlant

    est, val = out / "excite", out / "validate"
    rc = (main(["excite", "--T", "20", "--seed", "0", "--plant", "mujoco", "--out", str(est)])
          or main(["excite", "--T", "10", "--seed", "7", "--plant", "mujoco", "--out", str(val)])
          # As the README advises for a contact plant: the default prediction-error method, each
          # channel weighted by its own misfit, the yaw damping estimated.
          or main(["identify", str(est / "log.csv"), "--validate", str(val / "log.csv"), "--noise", "estimate",
                   "--estimate", "m,Iz,J,friction,yaw_damping", "--out", str(out)]))
    if rc:
        return rc
    lumped, got = MujocoPlant(RobotParams()).lumped_params(), RobotParams.from_toml(out / "robot.toml")
    print("identified / lumped (the rigid parameters of the bodies as built): "
          + ", ".join(f"{k} {getattr(got, k) / getattr(lumped, k):.3f}" for k in ("m", "Iz", "J"))
          + f", friction {got.friction:.3g} N m s/rad (lumped {lumped.friction:g})")
    return 0


def _demo_robustness(out: Path) -> int:
    """The demo's robustness section: the EKF-fed offset-free NMPC and the true-state loop from
    rest on four members of the plant family (family.png, runs.json); skipped without mujoco."""
    try:
        import mujoco  # noqa: F401
    except ImportError as exc:
        print(f"skipped: mujoco is not importable ({exc}); it is the optional extra omnictrl[mujoco]")
        return 0
    from .. import fileio
    from ..plants import PlantFamily
    from ..plotting import plot_family_spread
    from ..robustness import family_run

    fam = PlantFamily(seed=0)
    runs = []
    for i in range(4):
        print(fam.member(i).describe())
        for pipe in ("truth", "ekf"):
            run, res = family_run(fam, i, pipe, "rti-of", "lem20", keep=True)
            runs.append((run, res))
            est = f", estimate RMSE {run.est_rmse * 1e3:.2f} mm (max {run.est_max * 1e3:.1f})" if run.est_rmse is not None else ""
            print(f"  {pipe:5s}: " + (f"raised {run.raised}" if run.raised else f"tracking RMSE after 4 s {run.rmse * 1e3:.2f} mm{est}, fallbacks {run.fallbacks}"))
    out = V.output_dir("--out", out)
    fileio.write_json(out / "runs.json", [r.to_dict() for r, _ in runs])
    fig, _ = plot_family_spread(runs)
    fileio.savefig(fig, out / "family.png")
    print(f"wrote {out / 'family.png'} and {out / 'runs.json'}")
    return 0


def _demo_drives(out: Path) -> int:
    """The demo's drives section: a four-wheel mecanum base with 24 V DC gear-motors planned
    under their voltage envelope, against today's torque box replayed through the same motors
    (envelope.png, box_plan.png, summary.json)."""
    from .. import fileio
    from ..model import OmniRobot
    from ..params import Limits, RobotParams
    from ..planning import PlanProblem, plan
    from ..plants import replay_through_motor
    from ..plotting import plot_torque_speed

    p = RobotParams.mecanum()
    box = p.replace(limits=Limits(tau_max=0.6, omega_max=p.limits.omega_max))
    pb = PlanProblem(start=[0, 0, 0], goal=[1.5, 1.0, 0.8], objective="time", N=50)
    out = V.output_dir("--out", out)
    rows = {}
    for name, q, fname, what in (("envelope", p, "envelope.png", "minimum-time plan under the voltage envelope"),
                                 ("box", box, "box_plan.png", "minimum-time plan in the 0.6 N m torque box, against the same motors")):
        res = plan(OmniRobot(q), pb)
        rep = replay_through_motor(p, res.trajectory, res.verification.replay, command="torque")
        rows[name] = {"status": res.status.value, "T [s]": res.T, "peak voltage needed [V]": rep.peak_voltage,
                      "replay steps outside the envelope": rep.outside, "goal miss through the motors [m]": rep.goal_miss}
        print(f"  {name:8s}: {res.status.value}, T = {res.T:.3f} s, peak voltage {rep.peak_voltage:.1f} V of {p.motor.v_bus:g}, "
              f"{100 * rep.outside:.1f} % of the 1 ms replay outside the envelope; through the motors it misses its goal by {rep.goal_miss * 1e3:.2f} mm")
        fig, _ = plot_torque_speed(p, res.trajectory, title=f"{what}: T = {res.T:.3f} s")
        fileio.savefig(fig, out / fname)
    fileio.write_json(out / "summary.json", rows)
    print(f"wrote {out / 'envelope.png'}, {out / 'box_plan.png'} and {out / 'summary.json'}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    # The verbs are run through the command line's own entry point, which registers this verb:
    # it hands itself over (args.run_verb, args.parse_verb) instead of being imported here.
    main, parse = args.run_verb, args.parse_verb

    out = V.output_dir("--out", args.out)
    anim = out / "animations"
    plan_argv = ["plan", "--start", "0,0,0", "--goal", "2,1,1.57", "--objective", "time", "--obstacle", "1,0.5,0.2", "--out", str(out / "plan")]
    mpc_argv = ["mpc", "--reference", "lemniscate", "--backend", "rti", "--horizon", "20", "--mismatch", "0.2", "--friction", "0.002", "--noise", "0.001", "--out", str(out / "mpc")]
    # a static obstacle on the lemniscate where the reference is at 2.5 s, a person crossing where it is at 3 s
    obstacle_argv = ["mpc", "--reference", "lemniscate", "--backend", "rti", "--T", "8", "--obstacle", "0.707,0.5,0.1", "--obstacle", "0.809,-2.524,0.25,0,1",
                     "--out", str(out / "obstacles")]
    sections: list[tuple[str, Callable[[], int]]] = [
        ("paper cases", lambda: main(["cases", "--out", str(out / "cases")])),
        ("animation: paper case 3, reloaded from its CSV", lambda: main(["animate", str(out / "cases" / "case3.csv"), "--out", str(anim / "case3.gif")])),
        ("inverse dynamics: lemniscate", lambda: main(["inverse", "--reference", "lemniscate", "--period", "20", "--amplitude", "1", "--out", str(out / "inverse")])),
        ("planning: minimum time around an obstacle", lambda: main(plan_argv)),
        ("animation: the plan", lambda: _demo_result(plan_argv, V.output_dir("--out", anim) / "plan.npz", parse) or main(["animate", str(anim / "plan.npz"), "--out", str(anim / "plan.gif")])),
        ("NMPC (RTI) on the lemniscate, plant +20 % mass and Iz, friction, noise", lambda: main(mpc_argv)),
        (
            "NMPC, offset-free 0.2 on the EKF's estimate and disturbance: encoders, gyro, a 10 Hz pose fix 50 ms late (estimation.png)",
            lambda: main(["mpc", "--reference", "lemniscate", "--backend", "rti", "--mismatch", "0.2", "--friction", "0.002", "--offset-free", "0.2",
                          "--estimator", "ekf", "--sensors", DEFAULT_SENSORS, "--out", str(out / "estimation")]),
        ),
        ("animation: the NMPC closed loop", lambda: _demo_result(mpc_argv, V.output_dir("--out", anim) / "mpc.npz", parse) or main(["animate", str(anim / "mpc.npz"), "--out", str(anim / "mpc.gif")])),
        ("obstacles: the NMPC (RTI) keeping clear of an obstacle on its path and of a person crossing at 1 m/s (obstacles.png)", lambda: main(obstacle_argv)),
        ("animation: the obstacles, the person moving", lambda: _demo_result(obstacle_argv, V.output_dir("--out", anim) / "obstacles.npz", parse)
         or main(["animate", str(anim / "obstacles.npz"), "--out", str(anim / "obstacles.gif")])),
        ("wheel-velocity loop: tuning with python-control", lambda: main(["tune", "--bandwidth", "20", "--phase-margin", "60", "--dt", "0.005", "--out", str(out / "tune")])),
        ("wheel-velocity loop: a small bandwidth x phase-margin sweep", lambda: main(["sweep", "--bandwidth", "5,10,20,40", "--phase-margin", "45,60,75", "--T", "10", "--fresh", "--out", str(out / "sweep")])),
        ("velocity loop vs NMPC vs feed-forward, +20 % mismatch", lambda: main(["compare", "--mismatch", "0.2", "--friction", "0.002", "--noise", "0.001", "--out", str(out / "compare")])),
        ("drives: a mecanum base planned under its 24 V motors' envelope, against today's torque box (envelope.png)", lambda: _demo_drives(out / "drives")),
        ("NMPC with voltage commands on the mecanum base (RTI, offset-free)",
         lambda: main(["mpc", "--preset", "mecanum", "--reference", "lemniscate", "--backend", "rti", "--offset-free", "1", "--out", str(out / "mecanum")])),
        ("identification on the MuJoCo contact plant", lambda: _demo_identification(out / "identify", main)),
        ("robustness: the EKF-fed offset-free NMPC from rest on four members of the plant family (family.png)", lambda: _demo_robustness(out / "robustness")),
        ("deployment: the RTI NMPC as standalone C, and its test harness", lambda: _demo_export(out / "export", main)),
    ]
    for title, run in sections:
        print(f"== {title}")
        rc = run()
        if rc:
            return rc
    print(f"demo done: results in {out}")
    return 0


def add_demo_command(sub: argparse._SubParsersAction) -> None:
    """``omnictrl demo``: every section of the demo."""
    p = sub.add_parser("demo", help="run every section of the demo")
    p.add_argument("--out", default="out/demo", help="output folder")
    p.set_defaults(func=cmd_demo)
