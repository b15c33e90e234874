"""Pieces that fall: rigid bodies simulated by MuJoCo (numpy in, numpy out).

MuJoCo collides meshes through their convex hulls. Each moving piece is a free body of uniform
density whose geometry is its hull; the scene's other objects are static hulls, and a plane at
the lowest static point stops anything that would fall forever. The part of a broken object
that stays put is no collider of its own moving pieces: its hull is the whole object before the
break (a pane's frame around the hole its shards fall out of), so the shards would start inside
it; convex decomposition (CoACD, V-HACD) would lift that and is left out.

Deterministic: a fixed time step (``1 / (fps * substeps)``, 64 substeps by default), the same model text for the same
inputs (numbers written with 17 digits), MuJoCo's own deterministic stepping.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Glass's density (kg / m^3): world units are metres.
DENSITY = 2500.0
#: Contacts are as stiff as the time step allows (MuJoCo's time constant, ``solref``, 2.5 steps:
#: its default of 20 ms let 4 mm shards landing at 1.4 m/s sink 11 mm into the table).
#: Sliding friction between pieces and what they land on (glass on wood, roughly).
FRICTION = 0.6


@dataclass(frozen=True)
class Body:
    """A moving piece at the break, world space.

    Attributes:
        vertices: ``(n, 3)`` its vertices (only their convex hull collides).
        centroid: ``(3,)`` its centre of mass.
        velocity: ``(3,)`` its linear velocity at the break (m/s).
        spin: ``(3,)`` its angular velocity at the break (rad/s, world axes).
    """

    vertices: np.ndarray
    centroid: np.ndarray
    velocity: np.ndarray
    spin: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass(frozen=True)
class Simulation:
    """Where each body is at each frame after the break.

    Attributes:
        times: ``(f,)`` seconds after the break of each sample.
        rotations: ``(f, b, 3, 3)`` each body's rotation since the break.
        positions: ``(f, b, 3)`` each body's centre of mass.
        penetration: ``(f,)`` the deepest contact penetration at each frame (metres, >= 0).
        energy: ``(f,)`` kinetic plus potential energy (J) at each frame.
        contacts: ``(f,)`` contacts at each frame.
        seconds: wall time of the simulation.
        excluded: body pairs left not to collide (their hulls overlapped at the start).
    """

    times: np.ndarray
    rotations: np.ndarray
    positions: np.ndarray
    penetration: np.ndarray
    energy: np.ndarray
    contacts: np.ndarray
    seconds: float
    excluded: tuple[tuple[int, int], ...] = ()

    def transform(self, frame: int, body: int, centroid: np.ndarray) -> np.ndarray:
        """``(4, 4)`` world transform of ``body`` at ``frame`` (its rest pose at the break has its
        centre of mass at ``centroid``)."""
        matrix = np.eye(4)
        matrix[:3, :3] = self.rotations[frame, body]
        matrix[:3, 3] = self.positions[frame, body] - self.rotations[frame, body] @ centroid
        return matrix


def _numbers(values) -> str:
    return " ".join(repr(float(v)) for v in np.asarray(values, dtype=np.float64).ravel())


def _hull_ok(points: np.ndarray) -> bool:
    """MuJoCo needs a hull with volume: at least four points not on one plane."""
    if len(points) < 4:
        return False
    centred = points - points.mean(axis=0)
    return bool(np.linalg.svd(centred, compute_uv=False)[-1] > 1e-9 * max(np.ptp(points, axis=0).max(), 1e-300))


def model_text(
    bodies: list[Body], colliders: list[np.ndarray], gravity, timestep: float, floor: float, excluded: tuple = ()
) -> str:
    """The MuJoCo model (MJCF) of the bodies, the static colliders and a floor plane at ``floor``;
    the body pairs ``excluded`` never collide."""
    assets, moving, still = [], [], []
    for k, body in enumerate(bodies):
        assets.append(f'<mesh name="piece{k}" vertex="{_numbers(body.vertices - body.centroid)}"/>')
        moving.append(
            f'<body name="piece{k}" pos="{_numbers(body.centroid)}"><freejoint/>'
            f'<geom type="mesh" mesh="piece{k}" density="{DENSITY!r}" friction="{FRICTION!r}" '
            'contype="1" conaffinity="3"/></body>'
        )
    for k, points in enumerate(colliders):
        if not _hull_ok(points):
            continue
        assets.append(f'<mesh name="static{k}" vertex="{_numbers(points)}"/>')
        still.append(f'<geom type="mesh" mesh="static{k}" friction="{FRICTION!r}" contype="2" conaffinity="1"/>')
    exclusions = "".join(f'<exclude body1="piece{a}" body2="piece{b}"/>' for a, b in excluded)
    return (
        f'<mujoco><option timestep="{timestep!r}" gravity="{_numbers(gravity)}" integrator="implicitfast">'
        '<flag energy="enable"/></option>'
        f'<default><geom solref="{2.5 * timestep!r} 1"/></default>'
        f"<asset>{''.join(assets)}</asset><worldbody>"
        f'<geom type="plane" size="0 0 1" pos="0 0 {floor!r}" friction="{FRICTION!r}" contype="2" conaffinity="1"/>'
        f"{''.join(still)}{''.join(moving)}</worldbody>"
        f"<contact>{exclusions}</contact></mujoco>"
    )


def _overlapping(model, data, count: int) -> tuple[tuple[int, int], ...]:
    """Pairs of moving bodies whose hulls overlap where they start: neighbours a hairline crack
    apart, whose hulls (of pieces that are not convex) cross. MuJoCo would push them apart at
    once, through the pane's thickness, adding energy: they are left not to collide."""
    pairs = set()
    for i in range(data.ncon):
        contact = data.contact[i]
        first, second = (int(model.geom_bodyid[g]) - 1 for g in contact.geom)
        if contact.dist < 0 and 0 <= first < count and 0 <= second < count:
            pairs.add((min(first, second), max(first, second)))
    return tuple(sorted(pairs))


def simulate(bodies: list[Body], colliders: list[np.ndarray], gravity, sample_times, timestep: float) -> Simulation:
    """Drop the bodies among the colliders and sample them at ``sample_times``.

    Args:
        bodies: the moving pieces, as they are at the break.
        colliders: ``(k_i, 3)`` vertices of each static object (its hull collides).
        gravity: ``(3,)`` m/s^2.
        sample_times: increasing seconds after the break (>= 0) to record the bodies at.
        timestep: seconds per MuJoCo step (each sample is at the nearest whole step).
    """
    import time

    import mujoco

    began = time.perf_counter()
    count = len(bodies)
    lowest = [points[:, 2].min() for points in colliders if len(points)] + [body.vertices[:, 2].min() for body in bodies]
    floor = float(min(lowest)) - 1.0 if lowest else -1.0
    model = mujoco.MjModel.from_xml_string(model_text(bodies, colliders, gravity, timestep, floor))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    excluded = _overlapping(model, data, count)
    if excluded:
        model = mujoco.MjModel.from_xml_string(model_text(bodies, colliders, gravity, timestep, floor, excluded))
        data = mujoco.MjData(model)
    for k, body in enumerate(bodies):
        start = model.jnt_dofadr[k]
        data.qvel[start : start + 3] = body.velocity
        data.qvel[start + 3 : start + 6] = body.spin  # a free joint's body axes: the world's at the start
    mujoco.mj_forward(model, data)
    samples = len(sample_times)
    rotations = np.zeros((samples, count, 3, 3))
    positions = np.zeros((samples, count, 3))
    penetration, energy, contacts = np.zeros(samples), np.zeros(samples), np.zeros(samples, dtype=np.int64)
    first = 1  # body 0 is the world
    steps = 0
    for k, seconds in enumerate(sample_times):
        target = int(round(float(seconds) / timestep))
        while steps < target:
            mujoco.mj_step(model, data)
            steps += 1
        rotations[k] = data.xmat[first : first + count].reshape(count, 3, 3)
        positions[k] = data.xpos[first : first + count]
        depths = [-data.contact[i].dist for i in range(data.ncon)]
        penetration[k] = max([0.0, *depths])
        energy[k] = float(data.energy.sum())
        contacts[k] = data.ncon
    return Simulation(
        np.asarray(sample_times, dtype=np.float64),
        rotations,
        positions,
        penetration,
        energy,
        contacts,
        time.perf_counter() - began,
        excluded,
    )
