"""The omni-wheel a :class:`~omnictrl.plants.MujocoPlant` builds, designed without MuJoCo:
the roller shape, the rim it makes (:func:`rim_envelope`), and the masses, inertias and
roller placements that give the rigid model's parameters (:func:`design_geometry`,
:class:`MujocoGeometry`). See *The mechanism* and *Roller shape* in
:mod:`omnictrl.plants.mujoco`, which re-exports these names and writes the MJCF from them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from .. import validation as V
from ..errors import ConfigError
from ..params import RobotParams

__all__ = ["RollerShape", "MujocoGeometry", "design_geometry", "rim_envelope"]


class RollerShape(str, Enum):
    """Shape of the passive rollers (see *Roller shape* in :mod:`omnictrl.plants.mujoco`)."""

    #: Prolate spheroids whose envelope follows the wheel circle (smooth rolling).
    ELLIPSOID = "ellipsoid"
    #: Spheres: the wheel is a polygon (for comparison: impacts at each roller change).
    SPHERE = "sphere"


def rim_envelope(shape: RollerShape | str, n: int, d: float, b: float, a: float, samples: int = 2001) -> np.ndarray:
    """Rim radius of a wheel of ``n`` equally spaced roller profiles, over one roller pitch.

    The radius in a direction of the wheel plane is the largest support function of the
    rollers' profiles in that direction (what a flat floor touches).

    Parameters
    ----------
    shape : RollerShape or str
    n : int
        Rollers in the wheel plane (all rows together), >= 3.
    d : float
        Distance of the roller centres from the axle (m).
    b : float
        Roller radius across its own axis (m).
    a : float
        Semi-axis of an ellipsoid along the rim tangent (m; ignored for spheres).
    samples : int
        Directions sampled over one pitch ``2 pi / n``.

    Returns
    -------
    numpy.ndarray, shape (samples,)
        The rim radius (m) from a roller centre (first sample) to the next one.
    """
    shape = V.choice("roller_shape", shape, RollerShape)
    alpha = np.linspace(0.0, 2.0 * math.pi / n, samples)
    R = np.full(samples, -np.inf)
    for k in (-1, 0, 1, 2):
        da = alpha - 2.0 * math.pi * k / n
        if shape is RollerShape.ELLIPSOID:
            h = d * np.cos(da) + np.sqrt((a * np.sin(da)) ** 2 + (b * np.cos(da)) ** 2)
        else:
            h = d * np.cos(da) + b
        R = np.maximum(R, h)
    return R


@dataclass(frozen=True)
class MujocoGeometry:
    """The masses, inertias and roller geometry a :class:`~omnictrl.plants.MujocoPlant` was built with.

    Attributes
    ----------
    chassis_mass : float
        kg.
    chassis_com : numpy.ndarray, shape (2,)
        The chassis's own centre of mass in the body frame (m), offset so the robot's is at 0.
    chassis_inertia : numpy.ndarray, shape (3,)
        Principal inertia of the chassis about its centre of mass (kg m^2), ``Izz`` last.
    hub_mass, roller_mass : float
        kg (each).
    hub_inertia : numpy.ndarray, shape (3,)
        Hub principal inertia (kg m^2): two diameters, then the axle.
    roller_inertia : numpy.ndarray, shape (3,)
        Roller principal inertia (kg m^2): two across, then about its own axle.
    armature : float
        Reflected rotor inertia on each hub joint (kg m^2): ``J`` minus hub and rollers.
    roller_centre : float
        Distance of the roller centres from the axle (m).
    roller_radius, roller_half_length : float
        Roller semi-axes across and along the rim tangent (m).
    rim_error : float
        Largest distance of the rim envelope from the circle of radius ``r`` (m).
    """

    chassis_mass: float
    chassis_com: np.ndarray
    chassis_inertia: np.ndarray
    hub_mass: float
    hub_inertia: np.ndarray
    roller_mass: float
    roller_inertia: np.ndarray
    armature: float
    roller_centre: float
    roller_radius: float
    roller_half_length: float
    rim_error: float


def design_geometry(p: RobotParams, shape: RollerShape, rollers: int, rows: int, roller_radius: float, row_spacing: float,
                    wheel_mass: float, roller_mass: float,
                    com_offset: tuple[float, float] = (0.0, 0.0)) -> tuple[MujocoGeometry, list[tuple[float, float]]]:
    """Masses, inertias and roller placements such that the lumped rigid parameters are ``p``'s
    (with ``com_offset`` zero; otherwise the robot's centre of mass lies ``com_offset`` (m, body
    frame) from the centre of the wheel layout, and its yaw inertia about it is ``p.Iz``).

    What :class:`~omnictrl.plants.MujocoPlant` builds, computed without MuJoCo (numpy and scipy only), so that a
    roller design's :attr:`MujocoGeometry.rim_error` can be known before building a plant.

    Parameters
    ----------
    p : RobotParams
        The robot: ``m``, ``Iz``, ``J``, ``r`` and the wheel layout.
    shape : RollerShape
    rollers, rows : int
        Rollers per row, and staggered rows (1 or 2).
    roller_radius : float
        Roller radius across its axle (m).
    row_spacing : float
        Distance between the rows' planes along the axle (m).
    wheel_mass, roller_mass : float
        Mass of one wheel (hub and rollers) and of one roller (kg).
    com_offset : tuple of 2 floats
        The robot's centre of mass from the centre of the wheel layout (m, body frame).

    Returns
    -------
    (MujocoGeometry, list of (float, float))
        The geometry and, per roller, ``(angle in the wheel plane (rad), offset along the
        axle (m))``.

    Raises
    ------
    ConfigError
        The design cannot give ``p``: rollers too large for the hub, rollers heavier than the
        wheel, wheels heavier than the robot or with more inertia than ``J`` or ``Iz`` allow.
    """
    from scipy.optimize import minimize_scalar

    r, b = p.r, roller_radius
    n_ring = rollers * rows
    # Roller profile: spheroid semi-axis along the tangent chosen (bounded scalar search) so
    # that the envelope's spread over a pitch is smallest; sqrt(b r) matches the circle's
    # curvature at the roller's middle and is the starting bracket.
    if shape is RollerShape.ELLIPSOID:
        a0 = math.sqrt(b * r)

        def spread(a: float) -> float:
            R = rim_envelope(shape, n_ring, r - b, b, a, samples=801)
            return float(R.max() - R.min())

        res = minimize_scalar(spread, bounds=(0.8 * a0, 1.6 * a0), method="bounded", options={"xatol": 1e-9 * r})
        a = float(res.x)
    else:
        a = b
    # Centre the envelope's extremes on r (a fixed point: the envelope moves with d by cos of
    # the angle from a roller's middle, slightly less than d itself).
    d = r - b
    for _ in range(4):
        R = rim_envelope(shape, n_ring, d, b, a)
        d -= 0.5 * float(R.max() + R.min()) - r
    R = rim_envelope(shape, n_ring, d, b, a)
    rim_error = float(np.abs(R - r).max())
    if d <= b:
        raise ConfigError.field("roller_radius", roller_radius, f"below half the wheel radius ({r / 2:g} m) so the hub has room")

    placements = []
    for j in range(rows):
        z = (j - (rows - 1) / 2.0) * row_spacing
        for k in range(rollers):
            placements.append((2.0 * math.pi * (k + j / rows) / rollers, z))

    m_hub = wheel_mass - n_ring * roller_mass
    if m_hub <= 0.0:
        raise ConfigError.field("roller_mass", roller_mass, f"below wheel_mass / (rollers * rows) = {wheel_mass / n_ring:g} kg")
    # The hub: a disc of the roller-centre radius; the rollers: solid spheroids.
    hub_I = np.array([m_hub * d * d / 4.0, m_hub * d * d / 4.0, m_hub * d * d / 2.0])
    I_spin = 0.4 * roller_mass * b * b
    I_across = 0.2 * roller_mass * (a * a + b * b)
    roller_I = np.array([I_across, I_across, I_spin])
    # The wheel assembly in the hub frame (x drive, y up, z along -axle), about the hub centre.
    Iw = np.diag(hub_I).astype(float)
    for beta, z in placements:
        c = np.array([d * math.cos(beta), d * math.sin(beta), z])
        t = np.array([-math.sin(beta), math.cos(beta), 0.0])
        Iw += I_spin * np.outer(t, t) + I_across * (np.eye(3) - np.outer(t, t))
        Iw += roller_mass * (c @ c * np.eye(3) - np.outer(c, c))
    J_wheel = float(Iw[2, 2])
    armature = p.J - J_wheel
    if armature < 0.0:
        raise ConfigError.field(
            "wheel_mass", wheel_mass, f"light enough that hub and rollers stay below J = {p.J:g} kg m^2 about the axle (they give {J_wheel:.3g})"
        )
    n = p.n_wheels
    m_c = p.m - n * wheel_mass
    if m_c <= 0.0:
        raise ConfigError.field("wheel_mass", wheel_mass, f"below m / {n} = {p.m / n:g} kg (the chassis needs mass)")
    pos = np.array([[w.distance * math.cos(w.position), w.distance * math.sin(w.position)] for w in p.wheels])
    off = np.asarray(com_offset, dtype=float)
    # The chassis's own centre of mass, placed so that the robot's lies at ``off``.
    com = (p.m * off - wheel_mass * pos.sum(axis=0)) / m_c
    Iz_wheels = n * float(Iw[1, 1]) + wheel_mass * float(((pos - off) ** 2).sum())
    Iz_c = p.Iz - Iz_wheels - m_c * float((com - off) @ (com - off))
    if Iz_c <= 0.0:
        raise ConfigError.field("params.Iz", p.Iz, f"above the wheels' own share {Iz_wheels + m_c * float(com @ com):.4g} kg m^2 (or lighter wheels)")
    geo = MujocoGeometry(
        chassis_mass=m_c,
        chassis_com=com,
        chassis_inertia=np.array([0.6 * Iz_c, 0.6 * Iz_c, Iz_c]),
        hub_mass=m_hub,
        hub_inertia=hub_I,
        roller_mass=roller_mass,
        roller_inertia=roller_I,
        armature=armature,
        roller_centre=d,
        roller_radius=b,
        roller_half_length=a,
        rim_error=rim_error,
    )
    return geo, placements
