"""Change detection on assys.sim's issue-12 scenes, scored against the renderer's exact per-pixel
truth: detection scenes (test pieces; fraction of the eroded piece seen, piece pixels SHADOW,
false foreground on unshadowed floor away from the piece, shadow interiors) and empty cells
(false foreground on floor pixels, shadows of outside things included). The background is learnt
from the same cell without the piece / the outside things (other exposures and jitter).

Run: .venv/bin/python bench/eval_change_sim.py [n_cells]   (figures in bench/RESULTS.md)
"""

import sys
import time
from dataclasses import replace

import cv2
import numpy as np

from assys.perception.change import BACKGROUND, FOREGROUND, SHADOW, ChangeDetector
from assys.sim import Renderer, RenderOptions, default_rig
from assys.sim.scenarios_perception import detection_scene, empty_scene, with_frame_effects

N = int(sys.argv[1]) if len(sys.argv) > 1 else 10
rig = default_rig()
cams = rig.cameras
cams = list(cams.values()) if isinstance(cams, dict) else list(cams)
ren = Renderer(cams, RenderOptions(noise_sigma=2.0), seed=0)


def eroded(m, px):
    return cv2.erode(m.astype(np.uint8), np.ones((2 * px + 1,) * 2, np.uint8)).astype(bool)


def learn_dets(bg_scene, rng):
    dets = [ChangeDetector((480, 640)) for _ in range(3)]
    for _ in range(8):
        fr = replace(with_frame_effects(bg_scene, rng), exposure=None)
        for c in range(3):
            dets[c].learn(ren.render(fr, c))
    return dets


t0 = time.time()
worst = []
shadow_stats = []
sh_in_obst = 0
fa = []
for i in range(N):
    rng = np.random.default_rng([7, i])
    sc = detection_scene(rng)
    bg = replace(sc, obstacles=())
    dets = learn_dets(bg, rng)
    for c in range(3):
        vt = ren.view_truth(sc, c)
        img = ren.render(sc, c)
        res = dets[c].classify(img)
        core = eroded(vt.obstacle, 2)
        if core.sum() > 0:
            seen = np.mean(res.labels[core] != BACKGROUND)
            worst.append((seen, i, c, int(core.sum())))
            sh_in_obst += int(np.sum(res.labels[core] == SHADOW))
        floor = vt.category == 0
        far = floor & ~cv2.dilate(vt.obstacle.astype(np.uint8), np.ones((21, 21), np.uint8)).astype(bool)
        sh = far & (vt.shadow_factor < 0.7)
        if sh.sum() > 200:
            shadow_stats.append(
                (
                    np.mean(res.labels[eroded(sh, 5) & far] == SHADOW) if (eroded(sh, 5) & far).any() else np.nan,
                    np.mean(np.isin(res.labels[sh], (0, 2))),
                )
            )
        nsh = far & ~vt.shadow
        fa.append(np.mean(res.labels[nsh] == FOREGROUND))
worst.sort()
print(
    "detection: views",
    len(worst),
    "worst seen",
    [(round(w[0], 4), w[1], w[2], w[3]) for w in worst[:6]],
    "shadow px in obstacle cores",
    sh_in_obst,
)
print("  FA on unshadowed floor far from obstacle: median %.5f max %.5f" % (np.median(fa), np.max(fa)))
if shadow_stats:
    a = np.array(shadow_stats)
    print(
        "  shadows (factor<0.7): interior SHADOW median %.3f min %.3f ; free fraction median %.3f min %.3f (n=%d)"
        % (np.nanmedian(a[:, 0]), np.nanmin(a[:, 0]), np.median(a[:, 1]), a[:, 1].min(), len(a))
    )
fa2 = []
fa2_all = []
for i in range(N):
    rng = np.random.default_rng([8, i])
    sc = empty_scene(rng)
    bg = replace(sc, outside=())
    dets = learn_dets(bg, rng)
    for c in range(3):
        vt = ren.view_truth(sc, c)
        res = dets[c].classify(ren.render(sc, c))
        floor = vt.category == 0
        fa2.append(np.mean(res.labels[floor] == FOREGROUND))
print(
    "empty: FA on floor pixels (shadows of outside things included): median %.5f q90 %.5f max %.5f"
    % (np.median(fa2), np.quantile(fa2, 0.9), np.max(fa2))
)
print("time %.1f s" % (time.time() - t0))
