"""How a bridge to a real robot (ROS 2, a vendor API) plugs into the fixed-rate loop.

Run: .venv/bin/python examples/robot_bridge_adapter.py [OUT_DIR] [--connect udp://127.0.0.1:PORT]

:func:`omnictrl.realtime.run` drives anything with three methods, ``read()`` (the newest
valid measurement, or None), ``write(u)`` (wheel torques, N m) and ``close()``: the
:class:`omnictrl.realtime.IO` protocol. ``BridgeIO`` below is that adapter around a robot's
own interface, which needs only ``latest_state()``, ``send_torques(u)`` and ``close()``:

- ``Ros2API``: a skeleton for ROS 2 (``rclpy`` is imported when it is constructed, never at
  module level: this script runs without ROS). Fill in the topics and message layout of your
  robot.
- ``ServePlantAPI``: a stand-in that talks to ``omnictrl serve-plant`` over UDP, so that this
  script runs as is. Without ``--connect`` it starts a plant server itself, on 127.0.0.1
  only, and stops it at the end; with ``--connect`` it uses yours (two terminals:
  ``omnictrl serve-plant --port 5600``, then this script with ``--connect udp://127.0.0.1:5600``).

Writes bridge.png (tracking) and timing.png (jitter and compute-time histograms) into OUT_DIR
(default out/examples/bridge). Set ``OMNICTRL_EXAMPLE_SHORT=1`` for a quick run (2 s instead
of 10 s).
"""

from __future__ import annotations

import os
import re
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import omnictrl as oc
from omnictrl.fileio import savefig
from omnictrl.plotting import plot_closed_loop
from omnictrl.realtime import UDPIO, PlantMeasurement, parse_url, plot_timing, run
from omnictrl.tuning import design_pi

SHORT = os.environ.get("OMNICTRL_EXAMPLE_SHORT", "") not in ("", "0")
RATE = 50.0  # Hz


class BridgeIO:
    """The adapter: a robot's interface as an :class:`omnictrl.realtime.IO`.

    ``api.latest_state()`` returns ``(counter, stamp, t, x, wheel_speeds)`` or None: a counter
    that increases with every new state, when it was measured on this machine's
    ``time.monotonic()`` (None if the robot's clock is not comparable: then the arrival time is
    used), the robot's time (s), the world state ``[X, Y, phi, Xdot, Ydot, phidot]`` and the
    wheel speeds (rad/s). The adapter never hands the loop an old, repeated or stale state:
    the loop's watchdog then sees no new measurement and stops the robot.
    """

    def __init__(self, api, nu: int, tau_max: float, *, max_age: float = 0.1) -> None:
        self.api, self.nu, self.tau_max, self.max_age = api, nu, tau_max, max_age
        self.last = 0
        self.sent = np.zeros(nu)  # the torques last sent: what the robot applies, as far as we know
        self.dropped = dict.fromkeys(("duplicate", "out_of_order", "stale", "bad_payload"), 0)
        self.log: list[PlantMeasurement] = []

    def read(self) -> PlantMeasurement | None:
        got = self.api.latest_state()
        if got is None:
            return None
        counter, stamp, t, x, omega = got
        now = time.monotonic()
        stamp = now if stamp is None else stamp
        x, omega = np.asarray(x, dtype=float), np.asarray(omega, dtype=float)
        if counter == self.last:
            return None  # nothing new (not counted: polling faster than the robot publishes)
        if counter < self.last:
            self.dropped["out_of_order"] += 1
            return None
        if now - stamp > self.max_age:
            self.dropped["stale"] += 1
            return None
        if x.shape != (6,) or omega.shape != (self.nu,) or not (np.all(np.isfinite(x)) and np.all(np.isfinite(omega))):
            self.dropped["bad_payload"] += 1
            return None
        self.last = counter
        m = PlantMeasurement(counter, stamp, now, float(t), x, omega, self.sent.copy(), ())
        self.log.append(m)
        return m

    def write(self, u) -> None:
        self.sent = np.clip(np.asarray(u, dtype=float), -self.tau_max, self.tau_max)
        self.api.send_torques(self.sent)

    def close(self) -> None:
        try:
            self.api.send_torques(np.zeros(self.nu))
        finally:
            self.api.close()


class Ros2API:
    """Skeleton of a ROS 2 robot interface (not run here): odometry in, wheel torques out.

    Adapt the topics and messages to your robot: the state from ``nav_msgs/Odometry`` (pose and
    *world-frame* twist; many drivers publish the twist in the body frame: rotate it), the wheel
    speeds from ``sensor_msgs/JointState``, the torques to ``std_msgs/Float64MultiArray``.
    """

    def __init__(self, nu: int, *, odom="/odom", joints="/joint_states", torques="/wheel_torques") -> None:
        import rclpy  # only when a ROS 2 bridge is built
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        rclpy.init()
        self._rclpy, self._msg = rclpy, Float64MultiArray
        self.node = rclpy.create_node("omnictrl_bridge")
        self.nu, self.counter, self.state, self.omega, self.t = nu, 0, None, np.zeros(nu), 0.0
        self.node.create_subscription(Odometry, odom, self._on_odom, 10)
        self.node.create_subscription(JointState, joints, self._on_joints, 10)
        self.pub = self.node.create_publisher(Float64MultiArray, torques, 10)

    def _on_odom(self, msg) -> None:
        p, q, v = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
        phi = float(np.arctan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2)))
        self.state = np.array([p.x, p.y, phi, v.linear.x, v.linear.y, v.angular.z])
        self.t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        self.counter += 1

    def _on_joints(self, msg) -> None:
        self.omega = np.asarray(msg.velocity[: self.nu], dtype=float)

    def latest_state(self):
        self._rclpy.spin_once(self.node, timeout_sec=0.0)  # bounded: never waits
        return None if self.state is None else (self.counter, None, self.t, self.state, self.omega)

    def send_torques(self, u) -> None:
        self.pub.publish(self._msg(data=[float(v) for v in u]))

    def close(self) -> None:
        self.node.destroy_node()
        self._rclpy.shutdown()


class ServePlantAPI:
    """A stand-in robot interface: ``omnictrl serve-plant`` over UDP (loopback only)."""

    def __init__(self, url: str, x0) -> None:
        self.io = UDPIO(*parse_url(url), x0=x0, keep_log=False)

    def latest_state(self):
        m = self.io.read()
        return None if m is None else (m.seq, m.stamp, m.t, m.x, m.omega)

    def send_torques(self, u) -> None:
        self.io.write(u)

    def close(self) -> None:
        self.io.close()


def start_plant_server(timeout: float = 60.0, *, args: tuple = (), duration: float = 300.0,
                       env: dict | None = None) -> tuple[subprocess.Popen, str]:
    """``omnictrl serve-plant`` on 127.0.0.1 and a free port (its options ``args``, serving one
    client for at most ``duration`` s); returns the process and its URL."""
    cmd = [sys.executable, "-m", "omnictrl", "serve-plant", "--port", "0", "--once", "--duration", f"{duration:g}", *args]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if select.select([proc.stdout], [], [], 0.5)[0]:
            m = re.search(r"udp://127\.0\.0\.1:\d+", proc.stdout.readline())
            if m:
                return proc, m.group(0)
        if proc.poll() is not None:
            break
    proc.kill()
    raise SystemExit("the plant server did not start")


def main(argv: list[str]) -> int:
    url = None
    if "--connect" in argv:
        i = argv.index("--connect")
        url, argv = argv[i + 1], argv[:i] + argv[i + 2 :]
    out = Path(argv[0] if argv else "out/examples/bridge")
    out.mkdir(parents=True, exist_ok=True)
    robot = oc.OmniRobot(oc.RobotParams())
    ref = oc.Lemniscate(amplitude=1.0, period=20.0)
    T = 2.0 if SHORT else 10.0
    loop = oc.VelocityLoop(robot, design_pi(robot, 20.0, 60.0), dt=1.0 / RATE)
    server = None
    if url is None:
        server, url = start_plant_server()
    try:
        io = BridgeIO(ServePlantAPI(url, ref.state(0.0)), robot.nu, robot.params.limits.tau_max)
        try:
            res = run(loop, io, RATE, T, reference=ref, name=f"velocity loop through BridgeIO at {RATE:g} Hz")
        finally:
            io.close()
    finally:
        if server is not None:
            server.wait(10)  # --once: it stops when this client says bye
    rt = res.realtime
    print(f"{res.name}: position RMSE {res.position_rmse * 1e3:.3f} mm as measured, {rt.plant_rmse * 1e3:.3f} mm of the plant")
    print(f"  {rt.line()}")
    fig, _ = plot_closed_loop(res, robot.params, title=f"{res.name} over {url}")
    savefig(fig, out / "bridge.png", dpi=100)
    fig, _ = plot_timing(res)
    savefig(fig, out / "timing.png", dpi=100)
    print(f"wrote bridge.png, timing.png in {out}")
    return 0 if rt.outcome == "completed" else 3


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
