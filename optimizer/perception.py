"""What each vehicle perceives: occlusion, distance-dependent noise, BEV rasters and perception regions.

Two rasters per vehicle, both drawn with OpenCV's polygon fill:

* the **BEV** (Sec. IV-B, step 2): a square raster in the vehicle's own frame,
  ``2·range_m`` wide, holding the boxes of the objects it perceives, at the
  poses it perceives them (true pose plus Gaussian noise whose std grows with
  distance), anti-aliased, values in [0, 1]; plus a label raster with each
  box's object index, from which [·]_π of Eq. (11) picks the common objects;
* the **perception region** G_i (Sec. IV-C): the ground inside the sensing
  range, on the road, not shadowed by any other object, as a boolean raster on
  a world grid over the road. The coverage term I(S_i) of Eq. (12) is the area
  of the union of these rasters (a raster, not shapely polygons: unions and
  marginal gains are then boolean ORs and counts, which the greedy needs
  thousands of times).

An object counts as perceived when it is inside the sensing range and at least
``min_visible_fraction`` of its five sample points (centre and corners, pulled
20 % towards the centre) can be seen: the segment from the observer to the
point crosses no other object's box (Liang-Barsky clipping against each box).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .scenario import Scenario
from .transforms import pixel_matrix, world_to_frame
from .world import World, box_corners

_SHIFT = 4  # fixed-point bits for OpenCV's sub-pixel polygon fill
_ARC_POINTS = 9


@dataclass(frozen=True)
class Perception:
    """Per-vehicle perception of one world (vehicle i is object i)."""

    resolution_m: float
    seen: tuple  # per vehicle: sorted object indices it perceives
    bev: np.ndarray  # (N, G, G) float32 in [0, 1]
    labels: np.ndarray  # (N, G, G) int32, object index or -1
    bbox: tuple  # per vehicle: (k, 4) int pixel boxes (col0, row0, col1, row1) of the seen objects
    region_col0: np.ndarray  # (N,) first world-grid column of each region window
    regions: tuple  # per vehicle: (rows, w) bool perception region on the world grid
    region_area_m2: np.ndarray  # (N,)
    grid_shape: tuple  # (rows, cols) of the world grid


def _segment_hits_boxes(origin: np.ndarray, points: np.ndarray, world: World, boxes: np.ndarray) -> np.ndarray:
    """(P, B) bool: does the segment origin→points[p] cross box ``boxes[b]``? (Liang-Barsky)."""
    c, s = np.cos(world.theta[boxes]), np.sin(world.theta[boxes])
    hx, hy = world.length[boxes] / 2, world.width[boxes] / 2

    def local(xy):  # world (…, 2) -> each box's frame (…, B)
        dx = xy[..., 0, None] - world.x[boxes]
        dy = xy[..., 1, None] - world.y[boxes]
        return c * dx + s * dy, -s * dx + c * dy

    ox, oy = local(origin[None])
    px, py = local(points)
    t_in = np.zeros(px.shape)
    t_out = np.ones(px.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        for o, p, h in ((ox, px, hx), (oy, py, hy)):
            d = p - o
            t1 = (-h - o) / d
            t2 = (h - o) / d
            t_in = np.fmax(t_in, np.fmin(t1, t2))
            t_out = np.fmin(t_out, np.fmax(t1, t2))
    return t_in <= t_out


def _visible_objects(world: World, i: int, rng_m: float, min_fraction: float) -> np.ndarray:
    """Indices of the objects vehicle i perceives (in range and not occluded)."""
    others = np.flatnonzero(np.arange(world.n_objects) != i)
    dist = np.hypot(world.x[others] - world.x[i], world.y[others] - world.y[i])
    cand = others[dist <= rng_m]
    if cand.size == 0:
        return cand
    diag = np.hypot(world.length, world.width).max()
    occ = others[dist <= rng_m + diag]
    corners = world.corners(cand)
    centre = np.stack([world.x[cand], world.y[cand]], axis=-1)
    pts = np.concatenate([centre[:, None], centre[:, None] + 0.8 * (corners - centre[:, None])], axis=1)  # (k, 5, 2)
    hits = _segment_hits_boxes(np.array([world.x[i], world.y[i]]), pts.reshape(-1, 2), world, occ)
    hits = hits.reshape(cand.size, 5, occ.size)
    hits &= occ[None, None, :] != cand[:, None, None]  # an object does not hide itself
    visible = ~hits.any(axis=2)
    return np.sort(cand[visible.mean(axis=1) >= min_fraction - 1e-9])


def shadow_polygon(origin: np.ndarray, corners: np.ndarray, far_m: float) -> np.ndarray:
    """Convex polygon (k, 2) covering a box and the ground it hides from ``origin``, out to ``far_m``."""
    rel = corners - origin
    centre_angle = np.arctan2(*rel.mean(axis=0)[::-1])
    ang = np.angle(np.exp(1j * (np.arctan2(rel[:, 1], rel[:, 0]) - centre_angle)))
    arc = centre_angle + np.linspace(ang.min(), ang.max(), _ARC_POINTS)
    far = origin + far_m * np.stack([np.cos(arc), np.sin(arc)], axis=-1)
    pts = np.concatenate([corners, far]).astype(np.float32)
    return cv2.convexHull(pts)[:, 0, :].astype(float)


def _fixed(pts_px: np.ndarray) -> np.ndarray:
    return np.round(pts_px * (1 << _SHIFT)).astype(np.int32)


def _region(world: World, i: int, rng_m: float, res: float, grid: tuple[int, int]) -> tuple[int, np.ndarray]:
    """(first column, (rows, w) bool) perception region of vehicle i on the world grid."""
    rows, cols = grid
    xi, yi = world.x[i], world.y[i]
    c0 = max(0, int(np.floor((xi - rng_m) / res)))
    c1 = min(cols, int(np.ceil((xi + rng_m) / res)))
    shadow = np.zeros((rows, max(c1 - c0, 0)), np.uint8)
    diag = np.hypot(world.length, world.width).max()
    others = np.flatnonzero(np.arange(world.n_objects) != i)
    near = others[np.hypot(world.x[others] - xi, world.y[others] - yi) <= rng_m + diag]
    origin = np.array([xi, yi])
    far = 1.25 * rng_m + diag
    for corners in world.corners(near):
        poly = shadow_polygon(origin, corners, far)
        px = np.stack([poly[:, 0] / res - 0.5 - c0, (world.half_width_m - poly[:, 1]) / res - 0.5], axis=-1)
        cv2.fillConvexPoly(shadow, _fixed(px), 1, lineType=cv2.LINE_8, shift=_SHIFT)
    xc = (np.arange(c0, c1) + 0.5) * res
    yc = world.half_width_m - (np.arange(rows) + 0.5) * res
    disc = (xc[None, :] - xi) ** 2 + (yc[:, None] - yi) ** 2 <= rng_m**2
    return c0, disc & (shadow == 0)


def perceive(scn: Scenario, world: World, seed: int | None = None) -> Perception:
    """Every vehicle's perceived objects, BEV rasters and perception region (seeded noise)."""
    sn = scn.sensing
    res, rng_m = sn.resolution_m_per_px, sn.range_m
    rng = np.random.default_rng(np.random.SeedSequence([scn.seed if seed is None else seed, 0xBE5]))
    size = int(round(2 * rng_m / res))
    px_mat = pixel_matrix(size, res)
    grid = (int(round(2 * world.half_width_m / res)), int(np.ceil(world.length_m / res)))
    n = world.n_vehicles
    bev = np.zeros((n, size, size), np.float32)
    labels = np.full((n, size, size), -1, np.int32)
    seen, bbox, col0, regions = [], [], np.zeros(n, int), []
    canvas = np.zeros((size, size), np.uint8)
    for i in range(n):
        objs = _visible_objects(world, i, rng_m, sn.min_visible_fraction)
        seen.append(objs)
        dist = np.hypot(world.x[objs] - world.x[i], world.y[objs] - world.y[i])
        sigma = sn.noise_std_m + sn.noise_growth_m_per_m * dist
        pose = (world.x[i], world.y[i], world.theta[i])
        corners = box_corners(
            world.x[objs] + rng.normal(0, 1, objs.size) * sigma,
            world.y[objs] + rng.normal(0, 1, objs.size) * sigma,
            world.theta[objs] + rng.normal(0, sn.heading_noise_rad, objs.size),
            world.length[objs], world.width[objs],
        )
        local = world_to_frame(pose, corners)
        pix = local @ px_mat[:2, :2].T + px_mat[:2, 2]
        canvas[:] = 0
        boxes = np.zeros((objs.size, 4), int)
        for k, (obj, poly) in enumerate(zip(objs, pix)):
            cv2.fillPoly(canvas, [_fixed(poly)], 255, lineType=cv2.LINE_AA, shift=_SHIFT)
            cv2.fillPoly(labels[i], [_fixed(poly)], int(obj), lineType=cv2.LINE_8, shift=_SHIFT)
            lo = np.clip(np.floor(poly.min(axis=0)).astype(int) - 1, 0, size)
            hi = np.clip(np.ceil(poly.max(axis=0)).astype(int) + 2, 0, size)
            boxes[k] = (lo[0], lo[1], hi[0], hi[1])
        bev[i] = canvas / np.float32(255)
        bbox.append(boxes)
        col0[i], reg = _region(world, i, rng_m, res, grid)
        regions.append(reg)
    area = np.array([r.sum() for r in regions], float) * res * res
    return Perception(
        resolution_m=res, seen=tuple(seen), bev=bev, labels=labels, bbox=tuple(bbox),
        region_col0=col0, regions=tuple(regions), region_area_m2=area, grid_shape=grid,
    )
