"""PNG figures that mirror the paper's Figs. 4-10 (q, qdot, tau per phase; q(kT), qdot(kT))."""

from __future__ import annotations

import os

import numpy as np


def _phase_masks(t: np.ndarray, t1: float | None, T1: float | None):
    t1 = t1 if t1 is not None else t[-1]
    T1 = T1 if T1 is not None else t[-1]
    return t <= T1 + 1e-9, t >= T1 - 1e-9


def write_figures(out_dir: str, t, q, v, tau, *, fault_time=None, phase1_end=None,
                  cycle: float = 1.0, q_desired=None) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)
    t = np.asarray(t)
    ph1, ph2 = _phase_masks(t, fault_time, phase1_end)
    specs = [
        ("fig4_joint1_phase1.png", 0, ph1, "Fig. 4: joint 1, phase 1"),
        ("fig5_joint5_phase1.png", 4, ph1, "Fig. 5: joint 5 (free after the failure), phase 1"),
        ("fig6_joint1_phase2.png", 0, ph2, "Fig. 6: joint 1 (driving), phase 2"),
        ("fig7_joint2_phase2.png", 1, ph2, "Fig. 7: joint 2 (held), phase 2"),
        ("fig8_joint5_phase2.png", 4, ph2, "Fig. 8: joint 5 (free), phase 2"),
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
            ax.plot(ks, data[idx, j], "o-", ms=3, label=f"joint {j + 1}")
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
