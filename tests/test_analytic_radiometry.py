"""Shading, motion and lens of the analytic tracer against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from kdpar import sanitize
from oracles.analytic.oracle import AnalyticOracle, AnalyticParams


def oracle(tmp_path, scene, w=64, h=64, **params):
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(scene))
    return AnalyticOracle(path, w, h, AnalyticParams(**params))


def grid(n):
    """Midpoints of an n x n grid of the unit square, (n*n, 2)."""
    u = (np.arange(n) + 0.5) / n
    a, b = np.meshgrid(u, u)
    return np.column_stack([a.ravel(), b.ravel()])


def camera_rays(cam, xy, w, h):
    """Pinhole ray directions of image points, from the documented mapping."""
    pos, look, up = (np.asarray(cam[k], float) for k in ("position", "look_at", "up"))
    f = (look - pos) / np.linalg.norm(look - pos)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    th = math.tan(math.radians(cam["fov"]) / 2)
    sx = (2 * xy[:, :1] - 1) * th * w / h
    sy = (1 - 2 * xy[:, 1:2]) * th
    d = f + sx * r + sy * u
    return pos, d / np.linalg.norm(d, axis=1, keepdims=True)


DOWN_CAMERA = {"position": [0, 5, 0], "look_at": [0, 0, 0], "up": [0, 0, -1], "fov": 50}


@pytest.mark.nojit
def test_point_light_on_a_diffuse_plane_matches_inverse_square_cosine(tmp_path):
    rho, intensity, lp = 0.6, 25.0, np.array([0.7, 2.0, -0.4])
    scene = {"camera": DOWN_CAMERA,
             "materials": {"m": {"type": "diffuse", "color": [rho] * 3}},
             "objects": [{"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0],
                          "material": "m"}],
             "lights": [{"type": "point", "position": lp.tolist(),
                         "intensity": [intensity] * 3}]}
    orc = oracle(tmp_path, scene, 48, 32)
    assert orc.dimensions == ("x", "y")
    xy = grid(40)
    res = orc.evaluate(xy, want_aux=True)
    o, d = camera_rays(DOWN_CAMERA, xy, 48, 32)
    t = -o[1] / d[:, 1]
    p = o + t[:, None] * d
    np.testing.assert_allclose(res.depth, t, rtol=1e-12)
    to_l = lp - p
    r2 = (to_l ** 2).sum(1)
    cos = to_l[:, 1] / np.sqrt(r2)
    expected = rho / math.pi * intensity * cos / r2  # L = rho/pi * I cos(theta) / r^2
    np.testing.assert_allclose(res.rgb, np.repeat(expected[:, None], 3, 1), rtol=1e-9)


def polygon_irradiance(verts, p, n, radiance):
    """Lambert's closed form: E = L/2 sum_i angle_i (n . unit(v_i x v_i+1))."""
    v = verts - p
    total = 0.0
    for i in range(len(v)):
        a, b = v[i], v[(i + 1) % len(v)]
        angle = math.acos(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
        g = np.cross(a, b)
        total += angle * np.dot(n, g / np.linalg.norm(g))
    return radiance * abs(total) / 2


def test_area_light_matches_the_polygon_irradiance(tmp_path):
    corner, eu, ev = np.array([-0.3, 1.0, -0.2]), np.array([0.8, 0, 0]), np.array([0, 0, 0.5])
    rho, radiance = 0.8, 3.0
    scene = {"camera": DOWN_CAMERA,
             "materials": {"m": {"type": "diffuse", "color": [rho] * 3}},
             "objects": [{"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0],
                          "material": "m"}],
             "lights": [{"type": "area", "corner": corner.tolist(), "edge_u": eu.tolist(),
                         "edge_v": ev.tolist(), "radiance": [radiance] * 3}]}
    orc = oracle(tmp_path, scene, 32, 32)
    assert orc.dimensions == ("x", "y", "light_u", "light_v")
    for xy in ((0.5, 0.5), (0.3, 0.7)):
        uv = grid(200)
        pts = np.column_stack([np.full((len(uv), 2), xy), uv])
        res, counts = sanitize.evaluate(orc, pts)
        assert counts == {"nan": 0, "inf": 0, "negative": 0}
        o, d = camera_rays(DOWN_CAMERA, np.array([xy]), 32, 32)
        p = o + (-o[1] / d[0, 1]) * d[0]
        quad = np.array([corner, corner + eu, corner + eu + ev, corner + ev])
        e = polygon_irradiance(quad, p, np.array([0, 1.0, 0]), radiance)
        got = res.rgb[:, 0].mean()
        assert got == pytest.approx(rho / math.pi * e, rel=2e-3)


def test_area_light_back_side_and_blocker_give_zero(tmp_path):
    blocker = {"type": "quad", "corner": [0.8, 0.5, -0.3], "edge_u": [0.4, 0, 0],
               "edge_v": [0, 0, 0.6], "material": "m"}
    scene = {"camera": DOWN_CAMERA,
             "materials": {"m": {"type": "diffuse", "color": [1, 1, 1]}},
             "objects": [{"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0],
                          "material": "m"}, blocker],
             "lights": [{"type": "area", "corner": [1.9, 1, -0.1], "edge_u": [0.2, 0, 0],
                         "edge_v": [0, 0, 0.2], "radiance": [5, 5, 5]},
                        {"type": "area", "corner": [-0.1, 1, -0.1], "edge_u": [0, 0, 0.2],
                         "edge_v": [0.2, 0, 0], "radiance": [5, 5, 5]}]}  # faces up
    pts = np.column_stack([np.full((400, 2), 0.5), grid(20)])  # the floor at the origin
    # the blocker hides the first light from the origin; the second faces away from it
    res = oracle(tmp_path, scene, 32, 32).evaluate(pts, want_aux=True)
    np.testing.assert_allclose(res.depth, 5.0)
    np.testing.assert_array_equal(res.rgb, 0.0)
    scene["objects"] = scene["objects"][:1]
    assert (oracle(tmp_path, scene, 32, 32).evaluate(pts).rgb > 0).all()


def moving_coverage(c0, v, r, d):
    """Fraction of tau in [0, 1] where the ray from the origin along unit d hits the
    sphere of radius r centred at c0 + v tau (|c - (c.d) d|^2 < r^2 is quadratic in tau)."""
    def perp(x):
        return x - np.dot(x, d) * d
    a0, a1 = perp(c0), perp(v)
    A, B, C = np.dot(a1, a1), 2 * np.dot(a0, a1), np.dot(a0, a0) - r * r
    disc = B * B - 4 * A * C
    if disc <= 0:
        return 0.0
    lo = (-B - math.sqrt(disc)) / (2 * A)
    hi = (-B + math.sqrt(disc)) / (2 * A)
    return max(0.0, min(hi, 1.0) - max(lo, 0.0))


def test_moving_sphere_time_averaged_coverage(tmp_path):
    c0, v, r = np.array([-0.8, 0.1, -5.0]), np.array([1.5, 0.2, 0.0]), 0.4
    cam = {"position": [0, 0, 0], "look_at": [0, 0, -1], "up": [0, 1, 0], "fov": 30,
           "shutter": [0.0, 1.0]}
    scene = {"camera": cam, "materials": {"e": {"type": "emissive", "radiance": [1, 1, 1]}},
             "objects": [{"type": "sphere", "center": c0.tolist(), "radius": r,
                          "material": "e", "velocity": v.tolist()}]}
    orc = oracle(tmp_path, scene, 40, 40)
    assert orc.dimensions == ("x", "y", "t")
    n_t = 20000
    ts = (np.arange(n_t) + 0.5) / n_t
    checked = 0
    for x in np.linspace(0.3, 0.7, 9):
        for y in (0.45, 0.5, 0.52):
            pts = np.column_stack([np.full(n_t, x), np.full(n_t, y), ts])
            got = orc.evaluate(pts).rgb[:, 0].mean()
            _, d = camera_rays(cam, np.array([[x, y]]), 40, 40)
            want = moving_coverage(c0, v, r, d[0])
            assert got == pytest.approx(want, abs=2.0 / n_t)
            checked += want > 0
    assert checked >= 12


def test_velocity_and_depth_rate_of_a_moving_sphere(tmp_path):
    # a sphere moving parallel to the image plane at depth z: dx/dt = C1 v shutter / z
    cam = {"position": [0, 0, 0], "look_at": [0, 0, -1], "up": [0, 1, 0], "fov": 40,
           "shutter": [0.25, 0.75]}
    scene = {"camera": cam, "materials": {"m": {"type": "diffuse", "color": [1, 1, 1]}},
             "objects": [{"type": "sphere", "center": [0, 0, -6], "radius": 1.0,
                          "material": "m", "velocity": [2.0, -1.0, 0.0]}]}
    orc = oracle(tmp_path, scene, 80, 60)
    # the ray through the image centre at t = 0.5 (time 0.5) hits the sphere's front point
    # t = 0 is time 0.25: the centre is at (0.5, -0.25, -6), so the centre ray hits
    # the sphere at depth 6 - sqrt(1 - 0.5^2 - 0.25^2)
    res = orc.evaluate(np.array([[0.5, 0.5, 0.0]]), want_aux=True)
    c1 = 0.5 * 60 / math.tan(math.radians(20))
    assert res.depth[0] == pytest.approx(6.0 - math.sqrt(1 - 0.25 - 0.0625), rel=1e-12)
    # projection of the moving hit point p + w t with w = velocity * shutter length
    p = res.depth[0] * np.array([0, 0, -1.0])
    w = np.array([2.0, -1.0, 0.0]) * 0.5
    assert res.velocity[0, 0] == pytest.approx(c1 * w[0] / -p[2], rel=1e-9)
    assert res.velocity[0, 1] == pytest.approx(-c1 * w[1] / -p[2], rel=1e-9)  # y down
    assert res.velocity[0, 2] == pytest.approx(np.dot(p, w) / np.linalg.norm(p), abs=1e-12)
    # static scene or no t dimension: zeros
    scene["objects"][0]["velocity"] = [0, 0, 0]
    res = oracle(tmp_path, scene, 80, 60).evaluate(np.array([[0.5, 0.5]]), want_aux=True)
    np.testing.assert_array_equal(res.velocity, 0.0)
    assert res.depth[0] == pytest.approx(5.0)


@pytest.mark.parametrize("depth_p", [3.0, 9.0])
def test_thin_lens_circle_of_confusion(tmp_path, depth_p):
    aperture, focus, w, h, fov = 0.2, 5.0, 200, 200, 30
    cam = {"position": [0, 0, 0], "look_at": [0, 0, -1], "up": [0, 1, 0], "fov": fov,
           "aperture": aperture, "focus_distance": focus}
    scene = {"camera": cam, "materials": {"e": {"type": "emissive", "radiance": [1, 1, 1]}},
             "objects": [{"type": "sphere", "center": [0, 0, -depth_p], "radius": 0.004,
                          "material": "e"}]}
    orc = oracle(tmp_path, scene, w, h)
    assert orc.dimensions == ("x", "y", "lens_u", "lens_v")
    c1 = 0.5 * h / math.tan(math.radians(fov / 2))
    coc = c1 * aperture * abs(1 / focus - 1 / depth_p)  # thin-lens CoC radius, pixels
    for v in (0.5, 0.8, 0.1, 0.35):
        # a rim sample of the concentric map: u = 1 -> radius 1, angle pi/4 (2v - 1)
        phi = 0.25 * math.pi * (2 * v - 1)
        # the point's image from this lens point, in pixels from the centre
        shift = c1 * aperture * (1 / focus - 1 / depth_p) * np.array([math.cos(phi),
                                                                      -math.sin(phi)])
        n = 401
        span = np.linspace(-3, 3, n)
        px, py = np.meshgrid(w / 2 + shift[0] + span, h / 2 + shift[1] + span)
        pts = np.column_stack([px.ravel() / w, py.ravel() / h, np.ones(n * n),
                               np.full(n * n, v)])
        hit = orc.evaluate(pts).rgb[:, 0] > 0
        assert hit.sum() > 20
        cx, cy = px.ravel()[hit].mean() - w / 2, py.ravel()[hit].mean() - h / 2
        assert math.hypot(cx, cy) == pytest.approx(coc, abs=0.02)
        assert cx == pytest.approx(shift[0], abs=0.02)
        assert cy == pytest.approx(shift[1], abs=0.02)


@pytest.mark.nojit
def test_mirror_reflects_and_max_depth_cuts(tmp_path):
    cam = {"position": [0, 1, 3], "look_at": [0, 0, 0], "up": [0, 1, 0], "fov": 20}
    scene = {"camera": cam, "background": [0.2, 0.3, 0.4],
             "materials": {"mir": {"type": "mirror", "color": [0.5, 0.5, 0.5]}},
             "objects": [{"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0],
                          "material": "mir"}]}
    pts = np.array([[0.5, 0.6]])
    got = oracle(tmp_path, scene, 16, 16).evaluate(pts).rgb[0]
    np.testing.assert_allclose(got, [0.1, 0.15, 0.2], rtol=1e-12)  # color * background
    got = oracle(tmp_path, scene, 16, 16, max_depth=0).evaluate(pts).rgb[0]
    np.testing.assert_array_equal(got, 0.0)


@pytest.mark.nojit
def test_glossy_lobe_follows_normalised_blinn_phong(tmp_path):
    e, ks, kd, intensity = 30.0, 0.5, 0.2, 10.0
    lp = np.array([0.0, 2.0, -2.0])
    scene = {"camera": {"position": [0, 2, 2], "look_at": [0, 0, 0], "fov": 60},
             "materials": {"g": {"type": "glossy", "color": [ks] * 3, "exponent": e,
                                 "diffuse": [kd] * 3}},
             "objects": [{"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0],
                          "material": "g"}],
             "lights": [{"type": "point", "position": lp.tolist(),
                         "intensity": [intensity] * 3}]}
    orc = oracle(tmp_path, scene, 32, 32)
    xy = np.array([[0.5, 0.5], [0.4, 0.55], [0.6, 0.45]])
    res = orc.evaluate(xy, want_aux=True)
    o, d = camera_rays({**scene["camera"], "up": [0, 1, 0]}, xy, 32, 32)
    p = o + res.depth[:, None] * d
    wi = lp - p
    r2 = (wi ** 2).sum(1)
    wi /= np.sqrt(r2)[:, None]
    hv = wi - d
    hv /= np.linalg.norm(hv, axis=1, keepdims=True)
    f = kd / math.pi + ks * (e + 8) / (8 * math.pi) * hv[:, 1] ** e
    np.testing.assert_allclose(res.rgb[:, 0], f * intensity * wi[:, 1] / r2, rtol=1e-9)


@pytest.mark.nojit
def test_a_moving_checker_moves_with_its_object(tmp_path):
    s, v = 0.5, np.array([0.7, 0.3, 0.0])
    cam = {"position": [0, 0, 5], "look_at": [0, 0, 0], "up": [0, 1, 0], "fov": 40}
    scene = {"camera": cam,
             "materials": {"c": {"type": "diffuse",
                                 "checker": {"colors": [[1, 1, 1], [0.25, 0.25, 0.25]],
                                             "scale": s}}},
             "objects": [{"type": "quad", "corner": [-10, -10, 0], "edge_u": [20, 0, 0],
                          "edge_v": [0, 20, 0], "material": "c", "velocity": v.tolist()}],
             "lights": [{"type": "point", "position": [0, 0, 5], "intensity": [10, 10, 10]}]}
    orc = oracle(tmp_path, scene, 32, 32)
    rng = np.random.default_rng(5)
    pts = rng.random((500, 3))
    res = orc.evaluate(pts, want_aux=True)
    o, d = camera_rays(cam, pts[:, :2], 32, 32)
    p = o + res.depth[:, None] * d
    np.testing.assert_allclose(p[:, 2], 0.0, atol=1e-12)
    rest = p - pts[:, 2:3] * v  # the quad's own point under the hit at time t
    cell = np.floor((rest[:, :2]) / s).sum(1) + np.floor(0.5)  # z: half a cell along n
    rho = np.where(cell.astype(int) % 2 == 0, 1.0, 0.25)
    to_l = np.array([0, 0, 5.0]) - p
    r2 = (to_l ** 2).sum(1)
    want = rho / math.pi * 10 * (to_l[:, 2] / np.sqrt(r2)) / r2
    np.testing.assert_allclose(res.rgb[:, 0], want, rtol=1e-9)
