"""PNG figures that mirror the paper's Figs. 4-10 (q, qdot, tau per phase; q(kT), qdot(kT))."""

from __future__ import annotations

import os

import numpy as np


def _phase_masks(t: np.ndarray, t1: float | None, T1: float | None):
    t1 = t1 if t1 is not None else t[-1]
    T1 = T1 if T1 is not None else t[-1]
    return t <= T1 + 1e-9, t >= T1 - 1e-9


def roles(result: dict) -> dict:
    """Which joints Figs. 4-8 show, from a result.json: the free joint, the phase-2 driver
    and a held one (the paper's 5, 1 and 2 on the PUMA), and the arm's joint names."""
    names = result.get("joint_names") or [f"joint_{i + 1}" for i in range(len(result["q_final"]))]
    fl, p2 = result["fault"], result["phase2"]
    free = names.index(fl.get("detected_joint") or fl["joint"]) if (
        fl.get("detected_joint") or fl.get("joint")) in names else 4 % len(names)
    driver = names.index(p2["driving_joint"]) if p2.get("driving_joint") in names else 0
    held = next(j for j in range(len(names)) if j not in (free, driver))
    return {"free": free, "driver": driver, "held": held, "names": names}


def write_figures(out_dir: str, t, q, v, tau, *, fault_time=None, phase1_end=None,
                  cycle: float = 1.0, q_desired=None, free: int = 4, driver: int = 0,
                  held: int = 1, names=None) -> list[str]:
    """Figs. 4-10 (file names keep the paper's numbering, with the arm's joint numbers)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)
    t = np.asarray(t)
    ph1, ph2 = _phase_masks(t, fault_time, phase1_end)
    names = list(names) if names is not None else [f"joint {j + 1}" for j in range(q.shape[1])]
    d, f, h = driver, free, held
    specs = [
        (f"fig4_joint{d + 1}_phase1.png", d, ph1, f"Fig. 4: {names[d]}, phase 1"),
        (f"fig5_joint{f + 1}_phase1.png", f, ph1,
         f"Fig. 5: {names[f]} (free after the failure), phase 1"),
        (f"fig6_joint{d + 1}_phase2.png", d, ph2, f"Fig. 6: {names[d]} (driving), phase 2"),
        (f"fig7_joint{h + 1}_phase2.png", h, ph2, f"Fig. 7: {names[h]} (held), phase 2"),
        (f"fig8_joint{f + 1}_phase2.png", f, ph2, f"Fig. 8: {names[f]} (free), phase 2"),
    ]
    written = []
    for name, j, mask, title in specs:
        fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
        ax[0].plot(t[mask], q[mask, j])
        if q_desired is not None:
            ax[0].axhline(q_desired[j], ls="--", c="gray", lw=0.8, label="q^d")
            ax[0].legend(loc="best")
        ax[1].plot(t[mask], v[mask, j])
        ax[2].plot(t[mask], tau[mask, j])
        for a, lab in zip(ax, (f"q{j + 1} [rad]", f"qdot{j + 1} [rad/s]", f"tau{j + 1} [N m]")):
            a.set_ylabel(lab)
            a.grid(alpha=0.3)
            if fault_time is not None:
                a.axvline(fault_time, c="r", lw=0.8)
        ax[0].set_title(title)
        ax[2].set_xlabel("t [s]")
        fig.tight_layout()
        path = os.path.join(out_dir, name)
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    # Figs. 9-10: q_i(kT), qdot_i(kT) at the cycle boundaries of phase 2
    t0 = phase1_end if phase1_end is not None else t[0]
    ks = np.arange(0, int((t[-1] - t0) / cycle) + 1)
    idx = np.clip(np.searchsorted(t, t0 + ks * cycle - 1e-9), 0, len(t) - 1)
    for name, data, lab in (("fig9_q_kT.png", q, "q_i(kT) [rad]"),
                            ("fig10_qdot_kT.png", v, "qdot_i(kT) [rad/s]")):
        fig, ax = plt.subplots(figsize=(7, 4))
        for j in range(data.shape[1]):
            ax.plot(ks, data[idx, j], "o-", ms=3, label=names[j])
        ax.set_xlabel("k (cycles after T1)")
        ax.set_ylabel(lab)
        ax.set_title("Fig. 9" if "fig9" in name else "Fig. 10")
        ax.grid(alpha=0.3)
        ax.legend(ncol=3, fontsize=8)
        fig.tight_layout()
        path = os.path.join(out_dir, name)
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written
