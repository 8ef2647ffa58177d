"""``recovery.gif``: the arm in 3D through the run, and the free joint against its goal
(matplotlib, no ROS).

Left, the arm as the polyline through its joint origins to the task point; from the
detection on, the links the failed joint carries are red; the target p^d is a green star and
the task point leaves a trail.  Right, q_B(t) of the failed joint against q_B^d, the
detection and the landing marked.  Title: time and the controller's phase.
"""

from __future__ import annotations

import io
from typing import Callable, Sequence

import numpy as np

from .robot import Robot

FRAME_STEP = 0.25        # s of run time per frame
FPS = 12                 # playback: 35 s of run in ~12 s


def frame_times(t: np.ndarray, step: float = FRAME_STEP) -> np.ndarray:
    """Indices into t of the frames: one every ``step`` seconds, the last sample included."""
    marks = np.arange(t[0], t[-1] + 1e-9, step)
    idx = np.unique(np.clip(np.searchsorted(t, marks - 1e-9), 0, len(t) - 1))
    if idx[-1] != len(t) - 1:
        idx = np.append(idx, len(t) - 1)
    return idx


def arm_points(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Joint origins (base first) and the task point: the polyline of the arm, (n + 1) x 3."""
    return np.vstack([robot.joint_origins(q), robot.fk(q)])


def write_gif(path: str, robot: Robot, t: np.ndarray, q: np.ndarray, phases: Sequence[str],
              *, failed: int | None = None, detected_at: float | None = None,
              p_desired: Sequence[float] | None = None, qB_d: float | None = None,
              step: float = FRAME_STEP, progress: Callable[[int, int], None] | None = None,
              size=(11.0, 4.2), dpi: int = 80) -> int:
    """Render the run to an animated GIF; returns the number of frames.  With ``failed`` and
    ``qB_d`` the free joint's angle is drawn beside the arm."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    idx = frame_times(np.asarray(t), step)
    pts = np.array([arm_points(robot, q[k]) for k in idx])
    tool = pts[:, -1]
    allp = pts.reshape(-1, 3)
    if p_desired is not None:
        allp = np.vstack([allp, np.asarray(p_desired, float)])
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    c, r = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 0.2) * 1.05

    # a fixed palette: an adaptive one spends its colours on the greys and loses the red
    # link and the green target
    pal = [int(255 * g / 15) for g in range(16) for _ in range(3)]
    for rgb in ((255, 0, 0), (200, 60, 60), (255, 150, 150), (0, 128, 0), (100, 200, 100),
                (31, 119, 180), (140, 180, 220), (255, 255, 255)):
        pal += list(rgb)
    pal_img = Image.new("P", (1, 1))
    pal_img.putpalette(pal + [0] * (768 - len(pal)))

    fig = plt.figure(figsize=size, dpi=dpi)
    side = failed is not None and qB_d is not None
    ax = fig.add_axes((0.0, 0.0, 0.4, 0.92) if side else (0.0, 0.0, 1.0, 0.92),
                      projection="3d")
    qb = q[:, failed] if side else None
    if side:
        # the failed joint's links are centimetres on a metre-sized arm: a close-up of them
        axz = fig.add_axes((0.36, 0.0, 0.32, 0.92), projection="3d")
        axq = fig.add_axes((0.74, 0.13, 0.24, 0.72))
        # wrapped onto q_B^d's turn: a link that went round shows where it is, not how often
        qb = qB_d + (qb - qB_d + np.pi) % (2 * np.pi) - np.pi
    frames = []
    for i, k in enumerate(idx):
        if side:
            _draw_free_joint(axq, t, qb, k, qB_d, detected_at, robot.joint_names[failed])
        ax.cla()
        ax.set_xlim(c[0] - r, c[0] + r); ax.set_ylim(c[1] - r, c[1] + r)
        ax.set_zlim(c[2] - r, c[2] + r)
        ax.set_xlabel("x"); ax.set_ylabel("y"); ax.set_zlabel("z")
        ax.view_init(elev=25, azim=-60)
        p = pts[i]
        broken = failed is not None and detected_at is not None and t[k] >= detected_at - 1e-9
        cut = failed if broken else len(p) - 1
        ax.plot(p[:cut + 1, 0], p[:cut + 1, 1], p[:cut + 1, 2], "-o", c="0.35", lw=3, ms=4)
        if broken:
            ax.plot(p[cut:, 0], p[cut:, 1], p[cut:, 2], "-o", c="red", lw=7, ms=9)
        ax.plot(tool[:i + 1, 0], tool[:i + 1, 1], tool[:i + 1, 2], c="tab:blue", lw=1)
        if p_desired is not None:
            ax.scatter(*np.asarray(p_desired, float), marker="*", s=120, c="green")
        if side:
            _draw_close_up(axz, p, failed, broken, p_desired)
        fig.suptitle(f"t = {t[k]:5.2f} s   {phases[k] if k < len(phases) else ''}",
                     fontsize=11)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi)
        frames.append(Image.open(buf).convert("RGB").quantize(palette=pal_img, dither=Image.Dither.NONE))
        if progress is not None:
            progress(i + 1, len(idx))
    plt.close(fig)
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(1000 / FPS),
                   loop=0, optimize=False, disposal=1)
    return len(frames)


CLOSE_UP = 0.15     # [m]: the close-up's half width around the failed joint


def _draw_close_up(ax, p: np.ndarray, failed: int, broken: bool, p_desired) -> None:
    """The links from the joint before the failed one to the task point, seen from nearby."""
    ax.cla()
    c = p[failed]
    ax.set_xlim(c[0] - CLOSE_UP, c[0] + CLOSE_UP); ax.set_ylim(c[1] - CLOSE_UP, c[1] + CLOSE_UP)
    ax.set_zlim(c[2] - CLOSE_UP, c[2] + CLOSE_UP)
    ax.set_xticklabels([]); ax.set_yticklabels([]); ax.set_zticklabels([])
    ax.view_init(elev=25, azim=-60)
    lo = max(failed - 1, 0)
    ax.plot(p[lo:failed + 1, 0], p[lo:failed + 1, 1], p[lo:failed + 1, 2], "-o", c="0.35",
            lw=4, ms=6)
    ax.plot(p[failed:, 0], p[failed:, 1], p[failed:, 2], "-o", c="red" if broken else "0.35",
            lw=7, ms=9)
    if p_desired is not None:
        ax.scatter(*np.asarray(p_desired, float), marker="*", s=160, c="green")
    ax.set_title("the failed joint's links", fontsize=9)


def _draw_free_joint(ax, t, qb, k, qB_d, detected_at, name) -> None:
    """q_B up to sample k against q_B^d (dashed), the detection a vertical line."""
    ax.cla()
    ax.set_xlim(t[0], t[-1])
    lo, hi = float(np.min(qb)), float(np.max(qb))
    pad = 0.05 * max(hi - lo, 0.1)
    ax.set_ylim(lo - pad, hi + pad)
    ax.axhline(qB_d, ls="--", c="green", lw=1.5, label="q_B^d")
    if detected_at is not None:
        ax.axvline(detected_at, c="red", lw=1, alpha=0.6, label="detected")
    ax.plot(t[:k + 1], qb[:k + 1], c="tab:blue", lw=2, label=name)
    ax.plot(t[k], qb[k], "o", c="red" if detected_at is not None and t[k] >= detected_at
            else "0.35", ms=6)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"{name} [rad]")
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)


def write_recovery_gif(out_dir: str, robot: Robot, t, q, phases, result: dict,
                       quiet: bool = False) -> str:
    """``out_dir/recovery.gif`` of a run from its trajectory and result.json (the failed
    joint and its detection time from there), with a progress bar on a terminal."""
    import os
    import sys

    from tqdm import tqdm

    from .figures import roles
    fl = result.get("fault") or {}
    failed = roles(result)["free"] if fl.get("detected_at") is not None else None
    path = os.path.join(out_dir, "recovery.gif")
    bar = tqdm(total=len(frame_times(np.asarray(t))), desc="recovery.gif", unit="frame",
               disable=quiet or None, file=sys.stderr, leave=False)

    def progress(i, n):
        bar.update(i - bar.n)

    try:
        qd = result.get("q_desired")
        write_gif(path, robot, np.asarray(t), np.asarray(q), list(phases), failed=failed,
                  detected_at=fl.get("detected_at"), p_desired=result.get("p_desired"),
                  qB_d=float(qd[failed]) if qd is not None and failed is not None else None,
                  progress=progress)
    finally:
        bar.close()
    return path
