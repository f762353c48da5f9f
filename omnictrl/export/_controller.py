"""The loaded export: :class:`CController`, an exported library driven through ctypes as a
controller (the Controller protocol), and the ctypes mirrors of the C structs it reads."""

from __future__ import annotations

import ctypes
import logging
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from .. import validation as V
from ..controller import ControlStep, TrackingController, check_measurement
from ..errors import ConfigError
from ..fileio import restore_nonfinite
from ..model import OmniRobot
from ..mpc.ipqp import qp_struct
from ..params import Limits, RobotParams

log = logging.getLogger(__name__)

#: Largest iteration cap of the exported QP that load_c accepts.
MAX_QP_ITER = 1000
_STATUS = {0: "ok", 1: "fallback", 2: "safe", 3: "stop", -1: "bad input"}
#: Why the bounded QP was not used (``omnictrl_qp.h``'s return codes, but 0: solved).
#: ``omnictrl_obs.h``'s verdicts: the ones that stop (a good solve, judged), and their codes.
_OBS_STOPS = (3, 4, 5, 6, 7, 9)
_OBS_NO_PLAN = 8
#: The verdicts' kinds in :func:`omnictrl.obstacles.verdict_message`.
_OBS_VERDICTS = {1: "margin", 2: "moving_out", 3: "brake", 4: "evade", 5: "hold", 6: "blocked_ref", 7: "blocked_held", 9: "intrude"}
#: ``omnictrl_obs.h``'s return codes of ``omnictrl_rti_set_obstacles``.
_OBS_SET = {-1: "too many", -2: "a non-finite value", -3: "a negative radius", -4: "a zero normal"}
_QP_FLAGS = {1: "the bounded QP was not certified within {cap} iterations", 2: "the bounded QP met a non-finite value",
             3: "the bounded QP's Newton system lost definiteness"}


def _config_struct(real) -> type:
    """``omnictrl_rti_config`` (omnictrl_rti.h) as a ctypes Structure."""

    class _Config(ctypes.Structure):
        _fields_ = [("tau_max", real), ("omega_max", real), ("fallback_samples", ctypes.c_int), ("safe_stop_after", real),
                    ("qp_max_iter", ctypes.c_int)]

    return _Config


def check_c_obstacles(obstacles: list) -> None:
    """What the C step takes: circles moving in straight lines and walls (a ConfigError naming
    the first other one)."""
    from ..obstacles import MovingObstacle, Wall

    for i, o in enumerate(obstacles):
        if not isinstance(o, (MovingObstacle, Wall)):
            raise ConfigError.field(f"obstacles[{i}]", type(o).__name__, "a MovingObstacle or a Wall (the C step predicts circles moving in straight lines)")


def _info_struct(real) -> type:
    """``omnictrl_rti_info`` (omnictrl_rti.h) as a ctypes Structure of the export's precision."""

    class _Info(ctypes.Structure):
        _fields_ = [("status", ctypes.c_int), ("qp_iterations", ctypes.c_int), ("used_qp", ctypes.c_int), ("qp_flag", ctypes.c_int),
                    ("qp_residual", real), ("qp_max_slack", real), ("obs_verdict", ctypes.c_int), ("obs_index", ctypes.c_int),
                    ("obs_other", ctypes.c_int), ("obs_value", real), ("obs_value2", real), ("obs_when", real),
                    ("n_fallbacks", ctypes.c_long), ("n_obstacle_stops", ctypes.c_long), ("n_qp", ctypes.c_long),
                    ("n_qp_capped", ctypes.c_long), ("n_steps", ctypes.c_long)]

    return _Info


def _load_verified(library: bytes, pre: str, digest: str):
    """The library from its verified bytes (a private copy), once it returns the manifest's SHA-256."""
    # A private copy of the verified bytes is what gets loaded: the loaded code is the code
    # that was hashed, and re-exporting into the same folder never meets a stale handle.
    tmp = tempfile.mkdtemp(prefix="omnictrl-c-")
    libpath = Path(tmp) / "controller.so"
    fd = os.open(libpath, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o700)
    with os.fdopen(fd, "wb") as fh:
        fh.write(library)
    try:
        L = ctypes.CDLL(str(libpath))
    except OSError as exc:  # not a shared library (the dynamic loader's reason, without the private path)
        why = str(exc).replace(str(libpath) + ": ", "").strip().splitlines()[-1][:200] if str(exc).strip() else type(exc).__name__
        raise ConfigError.field("library", f"lib{pre}.so", f"a shared library that loads ({why})") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    # Before anything else of it is called: the library must be the one built for this manifest.
    ident = getattr(L, f"{pre}_manifest_sha256", None)
    if ident is None:
        raise ConfigError.field("library", f"lib{pre}.so", f"a library built from this export's sources (it has no {pre}_manifest_sha256)")
    ident.restype, ident.argtypes = ctypes.c_char_p, []
    got = ident()
    got = got.decode("ascii", "replace") if got is not None else None
    if got != digest:
        raise ConfigError.field(
            "library", f"lib{pre}.so",
            f"the library built for this manifest.json (it returns manifest SHA-256 {str(got)[:16]}..., the manifest hashes to {str(digest)[:16]}...)",
        )
    return L


class CController(TrackingController):
    """An exported controller, loaded through ctypes (see :func:`load_c`).

    ``step(x, t)`` gives the C step the reference window at ``t`` (computed here, as the
    Python controllers do) and returns a :class:`ControlStep` whose ``solve_time`` is the
    wall time of the C call alone. ``info()`` returns the C step's counters.

    Parameters
    ----------
    manifest : dict
        The export's manifest, as :func:`load_c` verified it; its ``manifest_sha256`` is what
        the library's ``<prefix>_manifest_sha256()`` must return, or nothing else is called.
    library : bytes
        The shared library's bytes (loaded from a private copy).
    reference : Reference or Trajectory, optional
        What to track.
    """

    def __init__(self, manifest: dict, library: bytes, *, reference=None, qp_max_iter: int | None = None) -> None:
        self.manifest = manifest
        try:
            self.kind = manifest["kind"]
            c = manifest["controller"]
            self.robot = OmniRobot(RobotParams.from_dict(restore_nonfinite(manifest, "params")))
            self.dt, self.nu = float(c["dt"]), int(c["nu"])
            self.N = int(c.get("N", 0))
            motor = None
            if c.get("motor") is not None:
                motor = self.robot.params.limits.motor
                if motor is None or motor.v_bus != float(c["motor"]["v_bus"]):
                    raise ConfigError.field("manifest.json", "controller.motor", "the motor of the exported robot's parameters")
            self.limits = Limits(tau_max=float(c["tau_max"]), omega_max=float(c["omega_max"]) if c.get("omega_max") is not None else float("inf"),
                                 motor=motor)
            pre, digest = str(manifest["prefix"]), manifest["manifest_sha256"]
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            if isinstance(exc, ConfigError):
                raise
            raise ConfigError.field("manifest.json", type(exc).__name__, f"the manifest of an omnictrl export ({exc})") from None
        self._preview = max(self.N, 1)
        self.n_fallbacks = 0
        self._obstacles: list = []
        self._last_status = "ok"
        self._obs_index: list[int] = []  # the C step's obstacle j -> its index in the list set
        self._real = ctypes.c_float if manifest["precision"] == "float" else ctypes.c_double
        self._np = np.float32 if manifest["precision"] == "float" else np.float64
        self._lib = L = _load_verified(library, pre, digest)
        size, rb, n_out = ctypes.c_long(), ctypes.c_int(), ctypes.c_int()
        if self.kind == "rti":
            N_out = ctypes.c_int()
            L.omnictrl_rti_sizes(ctypes.byref(size), ctypes.byref(rb), ctypes.byref(N_out), ctypes.byref(n_out))
            if N_out.value != self.N:
                raise ConfigError.field("library", pre, f"a library of horizon {self.N} (it has {N_out.value})")
        else:
            L.omnictrl_vel_sizes(ctypes.byref(size), ctypes.byref(rb), ctypes.byref(n_out))
        if rb.value != ctypes.sizeof(self._real) or n_out.value != self.nu:
            raise ConfigError.field("library", pre, "a library matching its manifest (precision and wheel count)")
        self._mem = ctypes.create_string_buffer(size.value)
        self._u = np.zeros(self.nu, dtype=self._np)
        self._x = np.zeros(6, dtype=self._np)
        ptr = ctypes.POINTER(self._real)
        self._ptr = ptr
        # Persistent buffers and their addresses, made once: each step only copies into them,
        # so the call costs what the C step costs plus ctypes' own few microseconds.
        rows = self.N + 1 if self.kind == "rti" else 1
        self._xw = np.zeros((rows, 6), dtype=self._np)
        self._uw = np.zeros((max(self.N, 1), self.nu), dtype=self._np)
        vp = ctypes.c_void_p
        self._addr = [ctypes.addressof(self._mem), *(a.ctypes.data for a in (self._x, self._xw, self._uw, self._u))]
        if self.kind == "rti":
            L.omnictrl_rti_step.restype = ctypes.c_int
            L.omnictrl_rti_step.argtypes = [vp, vp, self._real, vp, vp, vp]
            L.omnictrl_rti_plan.restype = None
            L.omnictrl_rti_plan.argtypes = [vp, vp, vp]
            cfg = _config_struct(self._real)()
            L.omnictrl_rti_default_config(ctypes.byref(cfg))
            if qp_max_iter is not None:
                cfg.qp_max_iter = int(qp_max_iter)
            self.qp_max_iter = int(cfg.qp_max_iter)
            rc = L.omnictrl_rti_init(self._mem, ctypes.byref(cfg))
            L.omnictrl_rti_get_info.restype = ctypes.POINTER(_info_struct(self._real))
            L.omnictrl_rti_get_info.argtypes = [vp]
            self._info_ptr = L.omnictrl_rti_get_info(self._mem)
        else:
            L.omnictrl_vel_step.restype = ctypes.c_int
            L.omnictrl_vel_step.argtypes = [vp, vp, vp, vp, vp]
            rc = L.omnictrl_vel_init(self._mem)
        if rc != 0:
            raise ConfigError.field("library", pre, f"an init that succeeds (returned {rc})")
        from ..mpc.base import MPCOptions, StateValidity

        self.validity = StateValidity(self.robot, self.limits, MPCOptions()) if self.kind == "rti" else None
        self._init_reference(reference)

    def __repr__(self) -> str:
        c = self.manifest["controller"]
        what = f"RTI NMPC, N = {self.N}" if self.kind == "rti" else f"VelocityLoop, kp {c['kp']:g}, ki {c['ki']:g}"
        return f"CController({what}, dt = {self.dt:g} s, {self.manifest['precision']}, robot {self.robot.params.name!r})"

    def _p(self, a: np.ndarray):
        return a.ctypes.data_as(self._ptr)

    def reset(self) -> None:
        """Forget the warm start (RTI) or zero the integrators (velocity loop)."""
        if self.kind == "rti":
            self._lib.omnictrl_rti_reset(self._mem)
        else:
            self._lib.omnictrl_vel_reset(self._mem)

    def set_disturbance(self, d: object | None) -> None:
        """A torque offset ``d`` (N m) the plant adds to every command (RTI only: the
        prediction uses ``u + d``). ``None``: zero."""
        if self.kind != "rti":
            return
        if d is None:
            self._lib.omnictrl_rti_set_disturbance(self._mem, None)
            return
        dv = np.ascontiguousarray(V.vector("d", d, self.nu, unit="N m"), dtype=self._np)
        self._lib.omnictrl_rti_set_disturbance(self._mem, self._p(dv))

    @property
    def obstacle_slots(self) -> int:
        """The obstacles the export was built for (``MPCOptions.obstacles``; 0: none)."""
        ob = self.manifest["controller"].get("obstacles") if self.kind == "rti" else None
        return int(ob["slots"]) if ob else 0

    def set_obstacles(self, obstacles) -> None:
        """The obstacles the C step keeps clear of from the next step on (as
        :meth:`omnictrl.NMPC.set_obstacles`): circles static or moving at a constant velocity
        (MovingObstacle, Obstacle, ``(x, y, radius[, vx, vy])``) and walls, at most
        :attr:`obstacle_slots` of them. A PathObstacle is refused: the C step predicts straight
        lines (set its current position and velocity each sample instead).

        Raises
        ------
        ConfigError
            If there are more than the slots, an entry is not an obstacle, or is a PathObstacle.
        """
        from ..obstacles import MovingObstacle, Wall, as_obstacles

        obs = as_obstacles(obstacles)
        cap = self.obstacle_slots
        if len(obs) > cap:
            raise ConfigError.field("obstacles", f"{len(obs)} obstacles", f"at most {cap} (the slots the C step was exported with: MPCOptions.obstacles)")
        check_c_obstacles(obs)
        circ = [(i, o) for i, o in enumerate(obs) if isinstance(o, MovingObstacle)]
        walls = [(i, o) for i, o in enumerate(obs) if isinstance(o, Wall)]
        cb = np.ascontiguousarray([[o.x, o.y, o.radius, o.vx, o.vy, o.t0] for _, o in circ] or np.zeros((0, 6)), dtype=self._np)
        wb = np.ascontiguousarray([[o.nx, o.ny, o.offset] for _, o in walls] or np.zeros((0, 3)), dtype=self._np)
        f = self._lib.omnictrl_rti_set_obstacles
        f.restype, f.argtypes = ctypes.c_int, [ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p]
        rc = f(self._mem, len(circ), cb.ctypes.data, len(walls), wb.ctypes.data)
        if rc != 0:  # the checks above make this a mismatch between library and manifest
            raise ConfigError.field("obstacles", f"{len(obs)} obstacles", f"what the C step accepts (it refused: {_OBS_SET.get(rc, rc)})")
        self._obstacles = obs
        self._obs_index = [i for i, _ in circ + walls]

    @property
    def obstacles(self) -> list:
        """The obstacles set (:meth:`set_obstacles`)."""
        return list(self._obstacles)

    def _obstacle_note(self, info) -> str:
        """The Python NMPC's words (:func:`omnictrl.obstacles.verdict_message`) for the C step's
        verdict on the obstacles ('' when clear)."""
        from ..obstacles import obstacle_name, verdict_message

        def name(j: int) -> str:
            i = self._obs_index[j] if 0 <= j < len(self._obs_index) else j
            return obstacle_name(self._obstacles[i] if 0 <= i < len(self._obstacles) else None, i)

        v, j = int(info.obs_verdict), int(info.obs_index)
        kind = _OBS_VERDICTS.get(v)
        if kind is None:
            return ""
        other = name(int(info.obs_other)) if kind == "evade" else ""
        return verdict_message(kind, name(j), float(info.obs_value), float(info.obs_value2), float(info.obs_when), other=other, backend="c")

    def info(self) -> dict:
        """The C step's counters: status, the bounded QP's iterations, flag, residual and
        largest soft-row slack of the last step; fallbacks, QP solves and steps since init."""
        if self.kind != "rti":
            return {}
        v = self._info_ptr.contents
        return {k: getattr(v, k) for k, _ in v._fields_}

    def last_qp(self) -> dict:
        """The data and solution of the RTI step's last bounded QP (``omnictrl_qp.h``), as
        NumPy copies: ``A`` (N, 6, 6), ``B`` (N, 6, nu), ``b`` (N, 6), ``Qd``, ``q`` (N + 1, 6),
        ``Rd``, ``r``, ``ulo``, ``uhi`` (N, nu), ``nrow`` (N + 1), the rows ``C`` (N + 1, M, 6),
        ``D`` (N + 1, M, nu), ``glo``, ``ghi``, ``rho`` (N + 1, M), ``x0`` (6), and the iterate
        ``x`` (N + 1, 6), ``u`` (N, nu). Meaningful after a step with ``info()["used_qp"]``."""
        if self.kind != "rti":
            raise ConfigError.field("controller", "a VelocityLoop export", "an RTI export (only it solves a QP)")
        rows = int(self.manifest["controller"]["qp"]["rows_per_stage"])
        f = self._lib.omnictrl_rti_last_qp
        f.restype, f.argtypes = ctypes.c_void_p, [ctypes.c_void_p]
        q = qp_struct(self._real, self.N, self.nu, rows).from_address(f(self._mem))
        out = {name: np.array(np.ctypeslib.as_array(getattr(q, name)), dtype=float if name != "nrow" else int) for name, _ in q._fields_}
        # column-major in C: A[k][i + 6 j]
        out["A"] = out["A"].reshape(self.N, 6, 6).transpose(0, 2, 1)
        out["B"] = out["B"].reshape(self.N, self.nu, 6).transpose(0, 2, 1)
        return out

    def step(self, x: object, t: float) -> ControlStep:
        """Torques for the measured state ``x`` at time ``t`` (s), from the C step."""
        x = check_measurement(x)
        t = V.finite("t", t)
        if self.validity is not None:
            self.validity.check(x)
        xr, ur = self._reference_at(t)
        self._x[:] = x
        m, px, pxw, puw, pu = self._addr
        if self.kind == "rti":
            self._xw[:] = xr
            self._uw[:] = ur
            t0 = time.perf_counter()
            rc = self._lib.omnictrl_rti_step(m, px, t, pxw, puw, pu)
            el = time.perf_counter() - t0
        else:
            self._xw[0] = xr[0]
            self._uw[0] = ur[0]
            t0 = time.perf_counter()
            rc = self._lib.omnictrl_vel_step(m, px, pxw, puw, pu)
            el = time.perf_counter() - t0
        status = _STATUS.get(int(rc), f"code {rc}")
        info = self._info_ptr.contents if self.kind == "rti" else None
        verdict = int(info.obs_verdict) if info is not None else 0
        if status != "ok" and verdict not in _OBS_STOPS:
            self.n_fallbacks += 1
        xp = up = None
        iters = 1
        note = ""
        if info is not None:
            # The plan, as the Python NMPC returns it: the closed loop holds a voltage command
            # at the mean of the wheel speeds now and at its next state.
            self._lib.omnictrl_rti_plan(m, self._xw.ctypes.data, self._uw.ctypes.data)
            xp, up = self._xw.astype(float), self._uw.astype(float)
            iters = max(1, int(info.qp_iterations))
            if verdict in (3, _OBS_NO_PLAN):
                xp = up = None  # braking: the plan is not what is applied (as the Python NMPC says)
            if self._obstacles and verdict:
                note = self._obstacle_note(info)
                if verdict in _OBS_STOPS and self._last_status != "stop":
                    log.warning("C step at t = %.3f s: %s", t, note)  # as the Python NMPC says it
        if status != "ok" and verdict not in _OBS_STOPS:
            note = f"C step returned {status}"
            flag = int(info.qp_flag) if info is not None else 0
            if flag in _QP_FLAGS:
                note += f" ({_QP_FLAGS[flag].format(cap=self.qp_max_iter)})"
            if verdict == _OBS_NO_PLAN:
                note += "; braking to rest (obstacles are set, and the feed-forward torque knows none)"
        self._last_status = status
        return ControlStep(self._u.astype(float), status, el, xp, up, iters, note)
