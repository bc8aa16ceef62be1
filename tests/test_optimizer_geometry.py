"""Eq. (10) transforms on hand-made cases, occlusion, perception regions, and the BEV-match priority (Eq. (11))."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pacp_optimizer.perception import perceive
from pacp_optimizer.problem import build_problem
from pacp_optimizer.scenario import load_scenario
from pacp_optimizer.transforms import (
    pixel_matrix,
    pixel_matrix_inverse,
    receiver_to_sender,
    rotation_matrix,
    translation_matrix,
    warp_to_receiver,
    world_to_frame,
)
from pacp_optimizer.world import KIND_PEDESTRIAN, KIND_VEHICLE, World, box_corners

SMALL = Path(__file__).resolve().parents[1] / "configs" / "scenarios" / "small.yaml"


def test_rotation_is_counter_clockwise_and_translation_homogeneous():
    np.testing.assert_allclose(rotation_matrix(np.pi / 2) @ [1, 0, 1], [0, 1, 1], atol=1e-12)
    np.testing.assert_allclose(translation_matrix(2, -3) @ [1, 1, 1], [3, -2, 1])
    np.testing.assert_allclose(pixel_matrix(200, 0.5) @ pixel_matrix_inverse(200, 0.5), np.eye(3), atol=1e-12)


def test_eq10_literal_when_the_sender_is_world_aligned():
    # Sender at (2, 1) facing +x; ego at (5, 3) facing +y. Eq. (10): Δx = 3, Δy = 2, Δθ = π/2.
    m = receiver_to_sender((5, 3, np.pi / 2), (2, 1, 0.0))
    np.testing.assert_allclose(m, translation_matrix(3, 2) @ rotation_matrix(np.pi / 2), atol=1e-12)
    # A point 1 m ahead of the ego is world (5, 4), which the sender sees at (3, 3).
    np.testing.assert_allclose(m @ [1, 0, 1], [3, 3, 1], atol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_transform_agrees_with_the_world_frame(seed):
    rng = np.random.default_rng(seed)
    pose_rx = (*rng.uniform(-50, 50, 2), rng.uniform(-np.pi, np.pi))
    pose_tx = (*rng.uniform(-50, 50, 2), rng.uniform(-np.pi, np.pi))
    world_pts = rng.uniform(-80, 80, (10, 2))
    in_rx = world_to_frame(pose_rx, world_pts)
    in_tx = world_to_frame(pose_tx, world_pts)
    mapped = (receiver_to_sender(pose_rx, pose_tx) @ np.c_[in_rx, np.ones(10)].T).T[:, :2]
    np.testing.assert_allclose(mapped, in_tx, atol=1e-9)


def _draw(pose, box, size=200, res=0.5) -> np.ndarray:
    img = np.zeros((size, size), np.float32)
    local = world_to_frame(pose, box_corners(*box)[0])
    pix = local @ pixel_matrix(size, res)[:2, :2].T + pixel_matrix(size, res)[:2, 2]
    cv2.fillPoly(img, [np.round(pix * 16).astype(np.int32)], 1.0, lineType=cv2.LINE_8, shift=4)
    return img


@pytest.mark.parametrize(
    "pose_rx, pose_tx",
    [((20, -2, 0.1), (45, 6, np.pi - 0.2)), ((0, 0, 0), (12, 3.5, 0)), ((10, 10, -1.0), (-5, 20, 2.5))],
)
def test_a_box_seen_by_two_vehicles_lands_on_itself(pose_rx, pose_tx):
    box = (30.0, 4.0, 0.3, 4.5, 1.8)  # x, y, θ, length, width in the world frame
    size, res = 1000, 0.1  # a fine raster, so that the test measures the transform, not pixelation
    seen_by_rx = _draw(pose_rx, box, size, res) > 0.5
    mapped = warp_to_receiver(_draw(pose_tx, box, size, res), pose_rx, pose_tx, res) > 0.5
    assert seen_by_rx.sum() > 500
    iou = (seen_by_rx & mapped).sum() / (seen_by_rx | mapped).sum()
    assert iou > 0.93
    # Shifting the sender by one metre moves the mapped box off itself.
    shifted = warp_to_receiver(_draw(pose_tx, box, size, res), pose_rx, (pose_tx[0] + 1, *pose_tx[1:]), res) > 0.5
    assert (seen_by_rx & shifted).sum() / (seen_by_rx | shifted).sum() < 0.7


def test_warp_window_matches_the_full_warp():
    full = warp_to_receiver(_draw((45, 6, 2.9), (30, 4, 0.3, 4.5, 1.8)), (20, -2, 0.1), (45, 6, 2.9), 0.5)
    roi = warp_to_receiver(_draw((45, 6, 2.9), (30, 4, 0.3, 4.5, 1.8)), (20, -2, 0.1), (45, 6, 2.9), 0.5, roi=(110, 60, 50, 40))
    # Equal up to OpenCV's fixed-point bilinear weights (1/32 steps).
    np.testing.assert_allclose(roi, full[60:100, 110:160], atol=1 / 32)


def _hand_world() -> World:
    # Ego at x=10 (lane y=-1.75), a car 10 m ahead in the same lane, a pedestrian hidden behind it,
    # another pedestrian in the open on the far shoulder.
    return World(
        n_vehicles=2,
        kind=np.array([KIND_VEHICLE, KIND_VEHICLE, KIND_PEDESTRIAN, KIND_PEDESTRIAN], np.int8),
        x=np.array([10.0, 20.0, 30.0, 30.0]), y=np.array([-1.75, -1.75, -1.75, 12.0]),
        theta=np.zeros(4), length=np.array([4.5, 4.5, 0.6, 0.6]), width=np.array([1.8, 1.8, 0.6, 0.6]),
        speed_kmh=np.zeros(2), length_m=100.0, half_width_m=13.5, lane_width_m=3.5, lanes_per_direction=3,
    )


def test_occlusion_and_perception_region():
    scn = load_scenario(SMALL)
    world = _hand_world()
    per = perceive(scn, world, seed=0)
    assert list(per.seen[0]) == [1, 3]  # the pedestrian behind the car is hidden
    assert 2 in per.seen[1]  # ... but the car in front sees it
    res = per.resolution_m
    col = lambda x: int(x / res) - per.region_col0[0]
    row = lambda y: int((world.half_width_m - y) / res)
    region = per.regions[0]
    assert not region[row(-1.75), col(30)]  # shadow of the car
    assert region[row(8.0), col(30)]  # open ground
    rr, cc = np.nonzero(region)
    xs = (cc + per.region_col0[0] + 0.5) * res
    ys = world.half_width_m - (rr + 0.5) * res
    assert np.hypot(xs - 10, ys + 1.75).max() <= scn.sensing.range_m  # nothing beyond the sensing range
    disc_on_road = per.grid_shape[0] * res * 2 * scn.sensing.range_m
    assert 0 < per.region_area_m2[0] < disc_on_road


def test_bev_match_is_one_for_identical_views_and_scales_with_link_quality():
    scn = load_scenario(SMALL).replace(sensing__noise_std_m=0, sensing__noise_growth_m_per_m=0, sensing__heading_noise_rad=0)
    pb = build_problem(scn, seed=0)
    links = np.flatnonzero([roi is not None for roi in pb.bev_match._roi])
    assert links.size > 0
    ones = np.ones(links.size)
    sharp = pb.bev_match(ones, ones, links)  # r = 1: no codec blur, q = 1
    # Identical (noise-free, undegraded) views score near 1; what is left is the pixelation of 0.5 m boxes.
    assert np.all(sharp > 0.85) and sharp.mean() > 0.9 and np.all(sharp <= 1 + 1e-9)
    np.testing.assert_allclose(pb.bev_match(ones, 0.5 * ones, links), 0.5 * sharp, rtol=0.1)
    blurred = pb.bev_match(np.full(links.size, 0.3), ones, links)
    assert np.all(blurred < sharp)


def test_priorities_are_in_range_and_zero_without_common_objects():
    pb = build_problem(load_scenario(SMALL), seed=1)
    P = pb.priorities(pb.rho, pb.A[pb.tx])
    assert np.all((P >= 0) & (P <= 1))
    none_common = np.array([np.intersect1d(pb.perception.seen[i], pb.perception.seen[j]).size == 0 for i, j in zip(pb.tx, pb.rx)])
    assert np.all(P[none_common] == 0)
