"""Draw docs/figures/mixer-quad-x.png (top view of the PX4 quad X) from mixer's own geometry.

Run from the repository root: ``python docs/figures/mixer-geometry.py``.
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mixer import ROTOR_SPIN, Rotors, effectiveness_matrix, rotor_positions  # noqa: E402


def main() -> None:
    rotors = Rotors()
    pos = rotor_positions(rotors)
    B = effectiveness_matrix(rotors)
    fig, ax = plt.subplots(figsize=(5.2, 5.2))
    # Top view, FRD: b1 (forward) up the page, b2 (right) to the right, b3 into the page.
    for i, (x, y, _) in enumerate(pos):
        ax.plot([0, y], [0, x], color="0.3", lw=4, zorder=1)
        ccw = ROTOR_SPIN[i] > 0
        ax.add_patch(plt.Circle((y, x), 0.09, color="C0" if ccw else "C2", alpha=0.35))
        a = np.linspace(0.3, 2 * np.pi - 0.3, 40) * (1 if ccw else -1) + np.pi / 2
        ax.plot(y + 0.11 * np.cos(a), x + 0.11 * np.sin(a), color="k", lw=1)
        ax.annotate("", xy=(y + 0.11 * np.cos(a[-1]), x + 0.11 * np.sin(a[-1])),
                    xytext=(y + 0.11 * np.cos(a[-3]), x + 0.11 * np.sin(a[-3])),
                    arrowprops=dict(arrowstyle="-|>", color="k"))
        ax.text(y, x, str(i + 1), ha="center", va="center", fontsize=16, weight="bold")
        above = x > 0
        label = (f"{'CCW' if ccw else 'CW'}, τ3 {'+' if B[3, i] > 0 else '−'}K_τ\n"
                 f"τ1 {B[1, i]:+.2f}, τ2 {B[2, i]:+.2f}")
        ax.text(y, x + (0.14 if above else -0.14), label, ha="center",
                va="bottom" if above else "top", fontsize=8)
    ax.annotate("", xy=(0, 0.13), xytext=(0, 0), arrowprops=dict(arrowstyle="-|>", lw=2))
    ax.annotate("", xy=(0.13, 0), xytext=(0, 0), arrowprops=dict(arrowstyle="-|>", lw=2))
    ax.text(0.01, 0.14, "b1 (front)", fontsize=9)
    ax.text(0.14, 0.01, "b2 (right)", fontsize=9)
    ax.text(-0.03, -0.05, "b3 ⊗ down", fontsize=9, ha="right")
    ax.set_xlim(-0.38, 0.38)
    ax.set_ylim(-0.42, 0.42)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title("PX4 quad X, seen from above (FRD body frame)\n"
                 f"ℓ = {rotors.arm_length} m, Θ = {rotors.arm_angle_deg:g}°, "
                 f"τ per unit W̃² with K_u = {rotors.k_u:g} N", fontsize=9)
    out = Path(__file__).with_name("mixer-quad-x.png")
    fig.tight_layout()
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    main()
