"""The seeded scenario generator: a six-lane highway with vehicles, parked cars and pedestrians.

Follows the paper's simulation set-up (Sec. VI-B): vehicles uniformly distributed
over a highway of ``road.length_m`` with ``lanes_per_direction`` lanes each way,
speeds uniform in ``traffic.speed_kmh``. Parked cars and pedestrians (the
occluder and the hidden road user of the system-model figure) stand on the
shoulders. World frame: x along the road (m, 0 at the west end), y to the left
of eastbound traffic (m, 0 on the median); eastbound lanes are at y < 0 with
heading 0, westbound lanes at y > 0 with heading π (counter-clockwise angles).

Every object is an oriented box; the connected vehicles are the first ``N``
objects, so object index ``i < N`` is vehicle ``i``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scenario import Scenario, ScenarioError

KIND_VEHICLE, KIND_PARKED, KIND_PEDESTRIAN = 0, 1, 2


@dataclass(frozen=True)
class World:
    """Ground truth of one scenario: boxes (m, rad) and the connected vehicles' speeds."""

    n_vehicles: int
    kind: np.ndarray  # (M,) int: KIND_*
    x: np.ndarray  # (M,) m, box centre
    y: np.ndarray  # (M,) m
    theta: np.ndarray  # (M,) rad, counter-clockwise from +x
    length: np.ndarray  # (M,) m, along theta
    width: np.ndarray  # (M,) m
    speed_kmh: np.ndarray  # (N,) km/h, connected vehicles only
    length_m: float  # road length
    half_width_m: float  # median to outer shoulder edge
    lane_width_m: float
    lanes_per_direction: int

    @property
    def n_objects(self) -> int:
        return int(self.kind.size)

    def corners(self, idx: np.ndarray | slice = slice(None)) -> np.ndarray:
        """(k, 4, 2) box corners in the world frame, counter-clockwise."""
        return box_corners(self.x[idx], self.y[idx], self.theta[idx], self.length[idx], self.width[idx])


def box_corners(x, y, theta, length, width) -> np.ndarray:
    """(k, 4, 2) corners, counter-clockwise, of oriented boxes given by centre, heading and size."""
    x, y, theta = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (x, y, theta))
    c, s = np.cos(theta), np.sin(theta)
    hl = np.asarray(length, dtype=float)[..., None] / 2 * np.array([1, -1, -1, 1])
    hw = np.asarray(width, dtype=float)[..., None] / 2 * np.array([1, 1, -1, -1])
    wx = x[:, None] + c[:, None] * hl - s[:, None] * hw
    wy = y[:, None] + s[:, None] * hl + c[:, None] * hw
    return np.stack([wx, wy], axis=-1)


def _lane_centres(lanes: int, lane_w: float) -> tuple[np.ndarray, np.ndarray]:
    """(y, heading) of every lane: eastbound (heading 0) at y < 0, westbound at y > 0."""
    k = np.arange(lanes)
    y = np.concatenate([-(k + 0.5) * lane_w, (k + 0.5) * lane_w])
    heading = np.concatenate([np.zeros(lanes), np.full(lanes, np.pi)])
    return y, heading


def _slot_positions(rng: np.random.Generator, n: int, rows: int, length: float, box_len: float, gap: float):
    """n distinct (row, x) places, uniform over rows × slots, boxes never closer than ``gap``."""
    slot = box_len + 2 * gap
    per_row = int(length // slot)
    pick = rng.choice(rows * per_row, size=n, replace=False)
    row, col = np.divmod(pick, per_row)
    x = col * slot + gap / 2 + box_len / 2 + rng.uniform(0, gap, size=n)
    return row, x


def generate_world(scn: Scenario, seed: int | None = None) -> World:
    """Places the scenario's vehicles, parked cars and pedestrians; ``seed`` overrides ``scn.seed``."""
    rng = np.random.default_rng(np.random.SeedSequence([scn.seed if seed is None else seed, 0x5EED]))
    rd, tr = scn.road, scn.traffic
    lanes = rd.lanes_per_direction
    lane_y, lane_heading = _lane_centres(lanes, rd.lane_width_m)
    n = tr.vehicles

    row, vx = _slot_positions(rng, n, 2 * lanes, rd.length_m, tr.vehicle_length_m, tr.min_gap_m)
    vy = lane_y[row] + rng.uniform(-0.3, 0.3, size=n)  # drift inside the lane
    vth = lane_heading[row] + rng.normal(0, 0.01, size=n)
    speed = rng.uniform(tr.speed_kmh[0], tr.speed_kmh[1], size=n)

    carriage = lanes * rd.lane_width_m
    shoulder_y = np.array([-(carriage + rd.shoulder_width_m / 2), carriage + rd.shoulder_width_m / 2])
    srow, px = _slot_positions(rng, tr.parked_cars, 2, rd.length_m, tr.vehicle_length_m, tr.min_gap_m)
    py = shoulder_y[srow]
    pth = np.where(srow == 0, 0.0, np.pi)

    # Pedestrians anywhere on a shoulder, clear of the parked cars.
    ped_x, ped_y = [], []
    half_ped = tr.pedestrian_size_m / 2
    band = (rd.shoulder_width_m - tr.pedestrian_size_m) / 2
    for _ in range(tr.pedestrians):
        for _attempt in range(1000):
            side = rng.integers(2)
            x = rng.uniform(half_ped, rd.length_m - half_ped)
            y = shoulder_y[side] + rng.uniform(-band, band)
            if np.all((np.abs(px - x) > tr.vehicle_length_m / 2 + half_ped + 0.2) | (srow != side)):
                break
        else:
            raise ScenarioError(f"{scn.source or scn.name}: no room on the shoulders for pedestrian {len(ped_x) + 1} beside the parked cars")
        ped_x.append(x)
        ped_y.append(y)

    m_ped = tr.pedestrians
    kind = np.concatenate([np.full(n, KIND_VEHICLE), np.full(tr.parked_cars, KIND_PARKED), np.full(m_ped, KIND_PEDESTRIAN)])
    return World(
        n_vehicles=n,
        kind=kind.astype(np.int8),
        x=np.concatenate([vx, px, np.array(ped_x, dtype=float)]),
        y=np.concatenate([vy, py, np.array(ped_y, dtype=float)]),
        theta=np.concatenate([vth, pth, rng.uniform(-np.pi, np.pi, size=m_ped)]),
        length=np.concatenate([np.full(n + tr.parked_cars, tr.vehicle_length_m), np.full(m_ped, tr.pedestrian_size_m)]),
        width=np.concatenate([np.full(n + tr.parked_cars, tr.vehicle_width_m), np.full(m_ped, tr.pedestrian_size_m)]),
        speed_kmh=speed,
        length_m=float(rd.length_m),
        half_width_m=float(carriage + rd.shoulder_width_m),
        lane_width_m=float(rd.lane_width_m),
        lanes_per_direction=lanes,
    )
