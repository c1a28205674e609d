"""The simulator's ray caster against an independent twin (sphere tracing of signed distances)."""

from __future__ import annotations

import numpy as np
import pytest

from occlupose.camera import Camera, Intrinsics
from occlupose.sim.body import body_primitives
from occlupose.sim.render import Primitives, render
from occlupose.sim.skeleton import SIM_INDEX, BodyDimensions

from naive import render_every_pixel

SMALL = Intrinsics(70.0, 70.0, 39.5, 29.5, 80, 60)


def sdf(points, prims):
    """Signed distance (a lower bound for ellipsoids) and object id of the nearest primitive."""
    dists, ids = [], []
    for box, oid in zip(prims.boxes, prims.box_ids):
        c, s = np.cos(box[6]), np.sin(box[6])
        p = points - box[:3]
        local = np.stack([c * p[:, 0] + s * p[:, 1], -s * p[:, 0] + c * p[:, 1], p[:, 2]], axis=1)
        q = np.abs(local) - box[3:6]
        dists.append(np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0))
        ids.append(oid)
    for cap, oid in zip(prims.capsules, prims.capsule_ids):
        a, b, r = cap[:3], cap[3:6], cap[6]
        ab = b - a
        h = np.clip(((points - a) @ ab) / max(ab @ ab, 1e-12), 0, 1)
        dists.append(np.linalg.norm(points - (a + h[:, None] * ab), axis=1) - r)
        ids.append(oid)
    for e, oid in zip(prims.ellipsoids, prims.ellipsoid_ids):
        rot, radii = e[3:12].reshape(3, 3), e[12:15]
        local = (points - e[:3]) @ rot / radii
        dists.append((np.linalg.norm(local, axis=1) - 1) * radii.min())  # a lower bound of the distance
        ids.append(oid)
    if prims.room.size:
        lo, hi = prims.room[:3], prims.room[3:]
        dists.append(np.minimum(points - lo, hi - points).min(axis=1))
        ids.append(0)
    d = np.stack(dists)
    return d.min(axis=0), np.asarray(ids)[d.argmin(axis=0)]


def sphere_trace(camera, prims, steps=400):
    h, w = camera.shape
    rays = np.concatenate([camera.ray_map.reshape(-1, 2).astype(float), np.ones((h * w, 1))], axis=1)
    direction = rays @ camera.T_world_camera[:3, :3].T
    unit = direction / np.linalg.norm(direction, axis=1, keepdims=True)
    origin = camera.T_world_camera[:3, 3]
    t = np.zeros(h * w)
    for _ in range(steps):
        d, _ = sdf(origin + t[:, None] * unit, prims)
        active = d > 5e-5
        if not active.any():
            break
        t[active] += np.maximum(d[active], 2e-5)
    _, ids = sdf(origin + t[:, None] * unit, prims)
    depth = t / np.linalg.norm(direction, axis=1)  # back to z-depth
    return depth.reshape(h, w), ids.reshape(h, w)


def a_scene():
    body = BodyDimensions(1.7, 1.1)
    points = np.zeros((17, 3))
    layout = {"head": (0, 0, 1.6), "neck": (0, 0, 1.45), "torso": (0, 0, 1.2), "left_shoulder": (0, 0.2, 1.42),
              "right_shoulder": (0, -0.2, 1.42), "left_elbow": (0.1, 0.3, 1.15), "right_elbow": (0.25, -0.25, 1.3),
              "left_hand": (0.3, 0.3, 1.0), "right_hand": (0.5, -0.2, 1.4), "left_hip": (0, 0.1, 0.9), "right_hip": (0, -0.1, 0.9),
              "left_knee": (0.15, 0.12, 0.5), "right_knee": (0.0, -0.12, 0.48), "left_foot": (0.05, 0.12, 0.07),
              "right_foot": (0.0, -0.12, 0.07), "left_toe": (0.2, 0.13, 0.02), "right_toe": (0.15, -0.13, 0.02)}
    for name, xyz in layout.items():
        points[SIM_INDEX[name]] = xyz
    points += [2.0, 1.5, 0.0]
    caps, ells = body_primitives(points, body)
    boxes = [[2.6, 1.4, 0.4, 0.5, 0.3, 0.4, 0.3], [1.2, 2.5, 1.0, 0.2, 0.3, 1.0, -0.7]]
    return Primitives.build([0, 0, 0, 4, 3, 2.5], boxes, [1, 2], caps, [1000] * len(caps), ells, [1000] * len(ells))


@pytest.mark.parametrize("eye, target", [((3.9, 0.2, 2.0), (2.0, 1.5, 0.9)), ((0.3, 2.8, 1.2), (2.2, 1.4, 0.8))])
def test_renderer_matches_sphere_tracing(eye, target):
    camera = Camera.look_at("cam", SMALL, eye=eye, target=target)
    prims = a_scene()
    fast = render(camera, prims)
    depth, ids = sphere_trace(camera, prims)
    close = np.abs(fast.depth_m - depth) < 2e-3
    assert close.mean() > 0.99  # silhouette pixels may differ where the ray grazes a surface
    assert (fast.object_id == ids).mean() > 0.99
    assert (fast.object_id == 1000).sum() > 100 and (fast.object_id == 1).sum() > 20


def test_normals_are_unit_and_face_the_camera():
    camera = Camera.look_at("cam", SMALL, eye=(3.9, 0.2, 2.0), target=(2.0, 1.5, 0.9))
    out = render(camera, a_scene())
    n = out.normal_camera.reshape(-1, 3)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-4)
    rays = np.concatenate([camera.ray_map.reshape(-1, 2), np.ones((n.shape[0], 1), np.float32)], axis=1)
    assert ((n * rays).sum(axis=1) <= 1e-6).all()


def test_a_fronto_parallel_wall_has_its_exact_depth():
    camera = Camera.look_at("cam", SMALL, eye=(0.5, 1.5, 1.2), target=(3.5, 1.5, 1.2))  # looking along +x at the x = 4 wall
    out = render(camera, Primitives.build([0, 0, 0, 4, 3, 2.5]))
    centre = out.depth_m[25:35, 35:45]
    np.testing.assert_allclose(centre, 3.5, atol=1e-5)
    assert (out.object_id == 0).all()


def _random_primitives(rng, n=12):
    """Boxes, capsules and ellipsoids anywhere around a camera at the origin area: in front, behind,
    crossing the camera plane, close and far."""
    boxes = np.column_stack([rng.uniform(-1, 5, (n, 3)), rng.uniform(0.02, 0.8, (n, 3)), rng.uniform(-np.pi, np.pi, n)])
    a = rng.uniform(-1, 5, (n, 3))
    caps = np.column_stack([a, a + rng.normal(0, 0.5, (n, 3)), rng.uniform(0.02, 0.3, n)])
    rots = []
    for _ in range(n):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        rots.append(q.reshape(-1))
    ells = np.column_stack([rng.uniform(-1, 5, (n, 3)), np.array(rots), rng.uniform(0.03, 0.5, (n, 3))])
    return Primitives.build([-2, -2, -1, 6, 6, 3], boxes, np.arange(1, n + 1), caps, 100 + np.arange(n), ells, 200 + np.arange(n))


@pytest.mark.parametrize("distortion", [(0.0,) * 5, (0.4, -2.6, 0.0003, -0.0002, 1.6)])
def test_culling_drops_no_pixel_that_a_primitive_hits(distortion):
    """Each primitive is tested only inside its pixel rectangle: the image is bit for bit the one
    that testing every primitive at every pixel gives, with primitives behind, across and in front
    of the camera plane, a wide lens and a distorted one."""
    rng = np.random.default_rng(5)
    seen = set()
    for trial in range(6):
        k = Intrinsics(60.0 if trial % 2 else 140.0, 60.0 if trial % 2 else 140.0, 59.5, 44.5, 120, 90, distortion)
        camera = Camera.look_at("cam", k, eye=rng.uniform(0.5, 3.5, 3), target=rng.uniform(0.5, 3.5, 3))
        prims = _random_primitives(rng)
        fast, slow = render(camera, prims), render_every_pixel(camera, prims)
        np.testing.assert_array_equal(fast.object_id, slow.object_id)
        np.testing.assert_array_equal(fast.depth_m, slow.depth_m)
        np.testing.assert_array_equal(fast.normal_camera, slow.normal_camera)
        seen |= set(np.unique(fast.object_id).tolist())
    assert len(seen) > 20  # the scenes are not empty: many primitives were drawn
