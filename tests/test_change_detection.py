"""Change detection (assys.perception.change) scored against exact truth on simulated frames.

Frames come from the simulator's renderer (textured tiled floor, lens distortion, exact box
silhouettes) without its noise, then numpy effects with known truth: a smooth per-channel
exposure / white-balance field, a sub-pixel shift (cv2.warpAffine, <= 0.5 px), fresh Gaussian
sensor noise per frame, darkened regions (cast shadows) and flat patches. Truth masks of the
rendered obstacles are exact: the difference between renders with a black and a white obstacle.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from assys.box import Box
from assys.perception.change import BACKGROUND, FOREGROUND, SHADOW, UNKNOWN, ChangeConfig, ChangeDetector, ChangeResult
from assys.sim import CellScene, Renderer, RenderOptions, default_rig

H, W = 480, 640
NOISE = 2.0


@pytest.fixture(scope="module")
def renderer():
    cameras = default_rig().cameras
    cameras = list(cameras.values()) if isinstance(cameras, dict) else list(cameras)
    return Renderer(cameras, RenderOptions(noise_sigma=0.0), seed=0)


@pytest.fixture(scope="module")
def floors(renderer):
    return [renderer.render(CellScene(), cam) for cam in range(3)]


def gain_field(rng, strength=1.0):
    """A smooth exposure and white-balance field: global 0.7-1.3, +-8 % per channel, +-20 %
    linear and quadratic variation across the image."""
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    x, y = (xx - W / 2) / W, (yy - H / 2) / H
    base = rng.uniform(0.7, 1.3)
    out = np.empty((H, W, 3), np.float32)
    for c in range(3):
        gx, gy, q = rng.uniform(-0.2, 0.2, 3) * strength
        out[..., c] = base * rng.uniform(0.92, 1.08) * (1 + gx * x + gy * y + q * (x * x + y * y))
    return out


def finish(img, rng, gain=None, shift=(0.0, 0.0)):
    """Exposure field, sub-pixel camera shift, sensor noise, uint8."""
    f = img.astype(np.float32)
    if gain is not None:
        f = f * gain
    if shift != (0.0, 0.0):
        m = np.float32([[1, 0, shift[0]], [0, 1, shift[1]]])
        f = cv2.warpAffine(f, m, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    f = f + rng.normal(0.0, NOISE, f.shape)
    return np.clip(np.round(f), 0, 255).astype(np.uint8)


def jitter(rng):
    return tuple(float(v) for v in rng.uniform(-0.5, 0.5, 2))


def learnt(floor, rng, config=ChangeConfig()):
    det = ChangeDetector((H, W), config)
    for _ in range(config.learn_frames):
        det.learn(finish(floor, rng))
    assert det.ready
    return det


def eroded(mask, px):
    return cv2.erode(mask.astype(np.uint8), np.ones((2 * px + 1, 2 * px + 1), np.uint8)).astype(bool)


def rendered_obstacle(renderer, cam, box, colour):
    """(image with the obstacle, image with a black obstacle, exact silhouette) of camera ``cam``."""
    img = renderer.render(CellScene(obstacle=box, obstacle_color_bgr=colour), cam)
    black = renderer.render(CellScene(obstacle=box, obstacle_color_bgr=(0, 0, 0)), cam)
    white = renderer.render(CellScene(obstacle=box, obstacle_color_bgr=(255, 255, 255)), cam)
    return img, black, np.any(black != white, axis=2)


# ---------------------------------------------------------------------------------------- API


def test_label_codes_follow_the_interface():
    assert (BACKGROUND, FOREGROUND, SHADOW, UNKNOWN) == (0, 1, 2, 3)


def test_python_config_defaults_are_the_cpp_defaults():
    from assys import _core

    assert ChangeConfig().to_core().to_dict() == _core.ChangeConfig().to_dict()


@pytest.mark.parametrize(
    "field, value",
    [("learn_frames", 0), ("ncc_min", 1.5), ("window_radius", 0), ("shadow_max_factor", 1.2), ("gain_min", 2.0)],
)
def test_config_out_of_range_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        ChangeConfig(**{field: value})


def test_config_wrong_type_names_the_field():
    with pytest.raises(ValueError, match="window_radius"):
        ChangeConfig(window_radius=2.5)


def test_bad_inputs_raise_clear_errors(floors):
    det = ChangeDetector((H, W))
    with pytest.raises(ValueError, match="not learnt"):
        det.classify(floors[0])
    with pytest.raises(ValueError, match=r"\(480, 640, 3\)"):
        det.learn(floors[0][:, :, 0])
    with pytest.raises(ValueError, match="uint8"):
        det.learn(floors[0].astype(np.float32))
    with pytest.raises(ValueError, match="at least 8 x 8"):
        ChangeDetector((4, 640))
    with pytest.raises(ValueError, match="rows, cols"):
        ChangeDetector(640)
    rng = np.random.default_rng(0)
    det = learnt(floors[0], rng)
    with pytest.raises(ValueError, match="unknown_mask"):
        det.classify(floors[0], unknown_mask=np.zeros((H, W - 1), np.uint8))
    with pytest.raises(ValueError, match="labels"):
        det.adapt(floors[0], np.zeros((H, W), np.int32))


def test_result_fields(floors):
    det = learnt(floors[0], np.random.default_rng(1))
    res = det.classify(floors[0])
    assert isinstance(res, ChangeResult)
    assert res.labels.shape == (H, W) and res.labels.dtype == np.uint8
    cfg = det.config
    assert res.gain_cells.shape == (cfg.gain_cells_y, cfg.gain_cells_x, 3)
    assert res.gain_valid and res.gain_samples > 1000
    assert set(res.timings_ms) == {"gain", "structure", "colour", "total"}
    assert 1.0 <= max(det.noise_sigma) <= 3.0  # the 2.0 grey-level noise of finish(), measured


# ------------------------------------------------------------------ false alarms: empty cell


def test_empty_frames_with_exposure_and_jitter_have_almost_no_foreground(floors):
    rng = np.random.default_rng(11)
    worst = 0.0
    for _cam, floor in enumerate(floors):
        det = learnt(floor, rng)
        for _ in range(6):
            res = det.classify(finish(floor, rng, gain_field(rng), jitter(rng)))
            fg = res.count(FOREGROUND) / res.labels.size
            worst = max(worst, fg)
            assert res.gain_valid
    assert worst <= 0.001, f"false foreground {100 * worst:.3f} % of the pixels (bound 0.1 %)"


def test_global_gain_is_measured(floors):
    rng = np.random.default_rng(12)
    det = learnt(floors[1], rng)
    gain = np.ones((H, W, 3), np.float32) * np.array([0.8, 1.1, 1.25], np.float32)
    res = det.classify(finish(floors[1], rng, gain))
    np.testing.assert_allclose(res.gain_median, [0.8, 1.1, 1.25], atol=0.02)
    assert res.count(FOREGROUND) <= 0.001 * res.labels.size


# ------------------------------------------------------------------------------- detection

OBSTACLE_COLOURS = {
    "floor grey": (100, 105, 109),  # the tiled floor's mean BGR
    "dark": (30, 30, 35),
    "brown cardboard": (60, 100, 150),
}


@pytest.mark.parametrize("name", list(OBSTACLE_COLOURS))
def test_obstacles_of_any_colour_are_foreground(renderer, floors, name):
    rng = np.random.default_rng(sum(map(ord, name)))
    colour = OBSTACLE_COLOURS[name]
    for cam, floor in enumerate(floors):
        det = learnt(floor, rng)
        for k in range(3):
            x, y = rng.uniform([650.0, -350.0], [1150.0, 350.0])
            side = (70.0, 200.0, 120.0)[k]
            box = Box.on_floor(x, y, (side, side, rng.uniform(300.0, 1200.0)), rng.uniform(0.0, 90.0))
            img, _, truth = rendered_obstacle(renderer, cam, box, colour)
            core = eroded(truth, 2)
            assert core.sum() > 100
            res = det.classify(finish(img, rng, gain_field(rng), jitter(rng)))
            seen = np.mean(res.labels[core] != BACKGROUND)
            assert seen >= 0.99, f"{name} cam {cam} box {k}: {100 * seen:.2f} % of the obstacle seen"
            assert not np.any(res.labels[core] == SHADOW)


def test_white_obstacle_on_a_light_floor_is_foreground(renderer, floors):
    rng = np.random.default_rng(21)
    colour = (235, 235, 235)
    for cam, floor in enumerate(floors):
        light = np.clip(floor.astype(np.float32) * 1.8, 0, 255)  # a light floor, ~190 grey
        det = learnt(light, rng)
        for k in range(3):
            x, y = rng.uniform([650.0, -350.0], [1150.0, 350.0])
            box = Box.on_floor(x, y, (150.0, 150.0, rng.uniform(300.0, 1000.0)), rng.uniform(0.0, 90.0))
            img, black, truth = rendered_obstacle(renderer, cam, box, colour)
            # Swap the floor under the exact coverage: black render = floor * (1 - coverage).
            uncovered = black.astype(np.float32) / np.maximum(floor.astype(np.float32), 1.0)
            composite = light * uncovered + (img.astype(np.float32) - black)
            res = det.classify(finish(composite, rng, gain_field(rng, 0.5), jitter(rng)))
            core = eroded(truth, 2)
            seen = np.mean(res.labels[core] != BACKGROUND)
            assert seen >= 0.99, f"cam {cam} box {k}: {100 * seen:.2f} % of the white obstacle seen"


def test_floor_grey_flat_patch_on_textured_floor_is_foreground(floors):
    """The case colour cannot see: a flat patch of exactly the floor's local mean colour."""
    rng = np.random.default_rng(31)
    for cam, floor in enumerate(floors):
        det = learnt(floor, rng)
        for k in range(4):
            cx, cy = rng.uniform([120, 120], [520, 360])
            radius = (10, 25, 40, 60)[k]
            mask = np.zeros((H, W), np.uint8)
            cv2.circle(mask, (int(cx), int(cy)), radius, 1, -1)
            truth = mask.astype(bool)
            img = floor.astype(np.float32).copy()
            img[truth] = floor[truth].reshape(-1, 3).mean(axis=0)  # same mean colour, no texture
            res = det.classify(finish(img, rng, gain_field(rng), jitter(rng)))
            core = eroded(truth, 2)
            seen = np.mean(res.labels[core] != BACKGROUND)
            assert seen >= 0.99, f"cam {cam} r={radius}px: {100 * seen:.2f} % of the flat patch seen"


# --------------------------------------------------------------------------------- shadows


def shadow_polygon(rng):
    c = rng.uniform([170, 170], [470, 310])
    corners = np.array([[-90, -70], [90, -70], [90, 70], [-90, 70]], float) + rng.uniform(-25, 25, (4, 2))
    return (c + corners).astype(np.int32)


def test_cast_shadows_are_shadow(floors):
    """A textured region darkened by 0.6 (same chroma, same texture): SHADOW where confident.

    A hard shadow edge is itself a change of structure, so a band around it is FOREGROUND (in
    doubt, foreground); the bound is on the shadow more than 10 px from its edge, and the
    whole shadow must be free (BACKGROUND or SHADOW) for the most part."""
    rng = np.random.default_rng(41)
    for cam, floor in enumerate(floors):
        det = learnt(floor, rng)
        for _ in range(2):
            mask = np.zeros((H, W), np.uint8)
            cv2.fillPoly(mask, [shadow_polygon(rng)], 1)
            truth = mask.astype(bool)
            img = floor.astype(np.float32)
            img[truth] *= 0.6
            res = det.classify(finish(img, rng, gain_field(rng), jitter(rng)))
            inner = eroded(truth, 10)
            as_shadow = np.mean(res.labels[inner] == SHADOW)
            assert as_shadow >= 0.90, f"cam {cam}: {100 * as_shadow:.1f} % of the shadow interior SHADOW"
            free = np.mean(np.isin(res.labels[truth], (BACKGROUND, SHADOW)))
            assert free >= 0.6, f"cam {cam}: only {100 * free:.1f} % of the shadow free"
            outside = ~cv2.dilate(mask, np.ones((21, 21), np.uint8)).astype(bool)
            assert np.mean(res.labels[outside] == FOREGROUND) <= 0.001


def test_shadow_over_most_of_the_view_is_not_an_exposure_change(floors):
    """A shadow (factor 0.6) over about 60 % of the view, in the first frame after learning:
    shadows only darken, so the gain field must follow the lit floor, not the shadowed majority
    (else the lit floor reads too bright and turns FOREGROUND: 98 % of it with per-cell medians
    and a fit started from their median). Beyond about 70 % of the cells the shadow wins (see
    docs/change-detection.md: still FOREGROUND, never less)."""
    rng = np.random.default_rng(43)
    for cam, floor in enumerate(floors):
        det = learnt(floor, rng)
        cut = int(rng.uniform(0.58, 0.62) * W)
        truth = np.zeros((H, W), bool)
        truth[:, :cut] = True
        img = floor.astype(np.float32)
        img[truth] *= 0.6
        res = det.classify(finish(img, rng, gain_field(rng, 0.5), jitter(rng)))
        lit = np.zeros((H, W), bool)
        lit[:, cut + 12 :] = True
        fg = np.mean(res.labels[lit] == FOREGROUND)
        assert fg <= 0.01, f"cam {cam}: {100 * fg:.1f} % of the lit floor FOREGROUND (gain {res.gain_median})"
        inner = eroded(truth, 10)
        free = np.mean(np.isin(res.labels[inner], (BACKGROUND, SHADOW)))
        assert free >= 0.9, f"cam {cam}: only {100 * free:.1f} % of the shadow interior free"


def test_dark_obstacle_with_its_shadow_is_never_shadow(renderer, floors):
    rng = np.random.default_rng(42)
    for cam, floor in enumerate(floors):
        det = learnt(floor, rng)
        for _k in range(3):
            x, y = rng.uniform([700.0, -300.0], [1100.0, 300.0])
            box = Box.on_floor(x, y, (180.0, 180.0, 500.0), rng.uniform(0.0, 90.0))
            img, _, truth = rendered_obstacle(renderer, cam, box, (45, 45, 50))
            # A shadow next to the obstacle, overlapping its silhouette's side.
            ys, xs = np.nonzero(truth)
            mask = np.zeros((H, W), np.uint8)
            cv2.rectangle(mask, (int(xs.mean()), int(ys.mean())), (int(xs.max()) + 60, int(ys.max()) + 60), 1, -1)
            shadowed = mask.astype(bool) & ~truth
            f = img.astype(np.float32)
            f[shadowed] *= 0.6
            res = det.classify(finish(f, rng, gain_field(rng), jitter(rng)))
            core = eroded(truth, 2)
            assert not np.any(res.labels[core] == SHADOW)
            assert np.mean(res.labels[core] != BACKGROUND) >= 0.99


# ------------------------------------------------------------------- unknown, saturation, gain


def test_arm_mask_is_unknown_not_background(floors):
    rng = np.random.default_rng(51)
    det = learnt(floors[2], rng)
    arm = np.zeros((H, W), np.uint8)
    cv2.line(arm, (50, 400), (420, 120), 1, 40)
    res = det.classify(finish(floors[2], rng, gain_field(rng), jitter(rng)), unknown_mask=arm)
    assert np.all(res.labels[arm > 0] == UNKNOWN)
    assert res.count(UNKNOWN) == np.count_nonzero(arm)
    res_bool = det.classify(finish(floors[2], rng), unknown_mask=arm.astype(bool))
    assert np.all(res_bool.labels[arm > 0] == UNKNOWN)


def test_saturated_pixels_are_unknown(floors):
    rng = np.random.default_rng(52)
    light = np.clip(floors[0].astype(np.float32) * 2.2, 0, 255)  # part of it clipped at 255
    det = learnt(light, rng)
    f = finish(light, rng)
    res = det.classify(f)
    clipped = np.all(light >= 254.0, axis=2) & np.all(f >= 250, axis=2)
    assert clipped.sum() > 100
    assert np.all(res.labels[clipped] == UNKNOWN)


def test_covered_camera_is_all_foreground(floors):
    """Lights off or lens covered: no gain can explain the frame, so nothing is proven free."""
    rng = np.random.default_rng(53)
    det = learnt(floors[0], rng)
    res = det.classify(np.full((H, W, 3), 3, np.uint8))
    assert not res.gain_valid
    assert res.count(FOREGROUND) == res.labels.size


# ---------------------------------------------------------------- adaptation and relearning


def test_still_obstacle_stays_foreground_after_1000_adapts(renderer, floors):
    rng = np.random.default_rng(61)
    cam = 0
    det = learnt(floors[cam], rng)
    box = Box.on_floor(900.0, 100.0, (200.0, 200.0, 400.0), 30.0)
    img, _, truth = rendered_obstacle(renderer, cam, box, (100, 105, 109))  # floor grey: the hard case
    bank = [finish(img, rng, gain_field(rng, 0.3), jitter(rng)) for _ in range(6)]
    core = eroded(truth, 2)
    for i in range(1000):
        frame = bank[i % len(bank)]
        res = det.classify(frame)
        det.adapt(frame, res.labels)
    res = det.classify(bank[0])
    seen = np.mean(res.labels[core] != BACKGROUND)
    assert seen >= 0.99, f"after 1000 adapts {100 * seen:.2f} % of the still obstacle seen"
    assert res.count(FOREGROUND) <= 3 * np.count_nonzero(cv2.dilate(truth.astype(np.uint8), np.ones((21, 21))))


def test_adapt_learns_a_slow_change_away_from_obstacles(floors):
    rng = np.random.default_rng(62)
    det = learnt(floors[1], rng)
    stained = floors[1].astype(np.float32).copy()
    stain = np.zeros((H, W), bool)
    stain[300:360, 100:200] = True
    stained[stain] = stained[stain].mean(axis=0)  # a flat stain: a structure change
    frame = finish(stained, rng)
    assert np.mean(det.classify(frame).labels[stain] == FOREGROUND) > 0.9
    # The stain is foreground, so plain adapt() keeps it; a fully adaptive model (margin 0) on
    # BACKGROUND pixels only never learns it either: adaptation is only where labels say so.
    labels_forced = np.zeros((H, W), np.uint8)  # the caller asserts: all background (e.g. operator)
    for _ in range(300):
        det.classify(frame)
        det.adapt(frame, labels_forced)
    assert np.mean(det.classify(frame).labels[stain] == FOREGROUND) < 0.05


def test_relearn_forgets_and_learns_the_new_cell(floors):
    rng = np.random.default_rng(63)
    det = learnt(floors[0], rng)
    rearranged = floors[0].copy()
    cv2.rectangle(rearranged, (200, 200), (320, 300), (90, 95, 99), -1)  # something placed for good
    assert det.classify(finish(rearranged, rng)).count(FOREGROUND) > 0.9 * 121 * 101
    det.relearn()
    assert not det.ready and det.frames_learnt == 0
    with pytest.raises(ValueError, match="not learnt"):
        det.classify(rearranged)
    for _ in range(det.config.learn_frames):
        det.learn(finish(rearranged, rng))
    res = det.classify(finish(rearranged, rng, gain_field(rng), jitter(rng)))
    assert res.count(FOREGROUND) <= 0.001 * res.labels.size


# ----------------------------------------------------------- the simulator's issue-12 scenes


def test_sim_test_pieces_are_seen_and_never_shadow():
    """assys.sim detection scenes (cylinders of 70 / 200 mm in the floor's grey, dark or light,
    random floors with paint, lamps with cast shadows, exposure fields, jitter), scored against
    the renderer's exact per-pixel truth; the background is learnt from the same cell without
    the test piece (other exposures and jitter). Seeded subset; the full run is in
    docs/change-detection.md."""
    from dataclasses import replace

    from assys.sim.scenarios_perception import detection_scene, with_frame_effects

    cameras = default_rig().cameras
    cameras = list(cameras.values()) if isinstance(cameras, dict) else list(cameras)
    ren = Renderer(cameras, RenderOptions(noise_sigma=2.0), seed=0)
    for i in range(3):
        rng = np.random.default_rng([7, i])
        scene = detection_scene(rng)
        empty = replace(scene, obstacles=())
        dets = [ChangeDetector((H, W)) for _ in cameras]
        for _ in range(dets[0].config.learn_frames):
            frame_scene = replace(with_frame_effects(empty, rng), exposure=None)
            for c, det in enumerate(dets):
                det.learn(ren.render(frame_scene, c))
        for c, det in enumerate(dets):
            truth = ren.view_truth(scene, c)
            res = det.classify(ren.render(scene, c))
            core = eroded(truth.obstacle, 2)
            if not core.any():
                continue
            seen = np.mean(res.labels[core] != BACKGROUND)
            assert seen >= 0.99, f"scene {i} cam {c}: {100 * seen:.2f} % of the test piece seen"
            assert not np.any(res.labels[core] == SHADOW), f"scene {i} cam {c}: test piece pixels SHADOW"
