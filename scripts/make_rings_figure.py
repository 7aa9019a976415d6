"""Draw docs/figures/rings.png: the next ring's taper and the tail gap, from the library.

Run in the project environment: ``python scripts/make_rings_figure.py``. Every line is computed
by shield_ik_core (Ring.transform, tail_gaps) on the default machine; only the radial scale of
the side view is stretched, so that millimetres show next to metres.
"""

import math
from pathlib import Path

import matplotlib
matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from shield_ik_core import (default_machine, matrix_from_euler_zyx, ring_from_parameters,  # noqa
                            tail_gaps)

OUT = Path(__file__).resolve().parents[1] / 'docs' / 'figures' / 'rings.png'


def main():
    machine = default_machine()
    tail = machine.tail_clearance
    ring = ring_from_parameters({})
    rho, r_s, length = tail.ring_outer_radius_m, tail.shield_inner_radius_m, tail.tail_length_m
    pitch = -0.004                      # nose up 4 mrad: the tail end goes down 25 mm
    position = machine.retracted_position() + [1.6, 0.0, 0.0]
    rotation = matrix_from_euler_zyx(0.0, pitch, 0.0)
    axis = rotation[:, 0]
    tail_x = position[0] - length * axis[0]
    gaps = tail_gaps(machine, position, rotation)
    origin, turn = ring.transform()

    fig, (side, front) = plt.subplots(1, 2, figsize=(12, 4.8), constrained_layout=True,
                                      gridspec_kw={'width_ratios': [1.7, 1]})
    # Side view of the top edge, the vertical in mm from the ring's outer surface (z = D_r/2).
    x = np.linspace(tail_x - 0.4, position[0] + 0.3, 200)
    skin = (position[2] + (x - position[0]) * axis[2] / axis[0] + r_s / axis[0] - rho) * 1e3
    side.plot(x, skin, color='tab:blue', lw=2, label='shield skin, inner surface (top)')
    side.axhline(0.0, color='0.3', lw=1)
    for k in range(0, 4):               # rings k, k-1, ... behind the face, and the new one
        left = -ring.width_m * (k + 1)
        side.fill_between([left, left + ring.width_m], -25, 0, color='0.85', ec='0.5')
        side.text(left + ring.width_m / 2, -14, f'ring k{"-" + str(k) if k else ""}',
                  ha='center', fontsize=8)
    top_face = origin[0] + ring.taper_m / 2       # widest side at 12 o'clock: w + t/2 there
    side.fill_between([0.0, top_face], -25, 0, color='tab:orange', alpha=0.4, ec='tab:orange')
    side.text(top_face / 2, -14, 'ring k+1', ha='center', fontsize=8)
    side.annotate(f'w + t/2 = {top_face:.2f} m at the widest side', (top_face, -25),
                  (top_face + 0.2, -40), fontsize=8, arrowprops=dict(arrowstyle='->'))
    for station, label in ((0.0, 'ring face, x = 0'), (tail_x, 'tail end station')):
        z_skin = np.interp(station, x, skin)
        side.annotate('', (station, 0), (station, z_skin),
                      arrowprops=dict(arrowstyle='<->', color='tab:red'))
        side.text(station + 0.08, z_skin / 2, f'{label}\n$\\Delta r$ = {z_skin:.1f} mm',
                  color='tab:red', fontsize=8, va='center')
    side.axvline(position[0], color='k', lw=0.8, ls=':')
    side.text(position[0] - 0.05, 95, 'x of B\n(shield origin)', ha='right', fontsize=8)
    side.set(xlabel='x in the ring frame {A} (m)',
             ylabel='height above the ring surface (mm)',
             title=f'Side view at 12 o\'clock, nose up {-1e3 * pitch:g} mrad (radial scale '
             'stretched)')
    side.set_ylim(-45, 110)
    side.legend(loc='upper left', fontsize=8)
    side.grid(True, alpha=0.3)

    # Front view (looking forward, +y to the left): the ring and the skin at the tail station,
    # the gap and the skin's offset drawn 20x around a ring of radius 3.
    beta = np.linspace(0, 2 * np.pi, 361)
    scale, drawn = 20.0, 3.0
    offset = (position - length * axis)[1:] * scale
    skin_r = drawn + scale * (r_s - rho)
    front.plot(-drawn * np.sin(beta), drawn * np.cos(beta), color='0.4', label='ring, D_r/2')
    front.plot(-(offset[0] + skin_r * np.sin(beta)), offset[1] + skin_r * np.cos(beta),
               color='tab:blue', label='skin at the tail end (gap, offset x20)')
    for i in (0, 3, 10, 17, 24):
        b = math.radians(machine.clock_angles_deg[i])
        front.plot(-2.8 * math.sin(b), 2.8 * math.cos(b), 'o', color='tab:green', ms=4)
        front.text(-2.3 * math.sin(b), 2.3 * math.cos(b), f'{i + 1}\n{1e3 * gaps[i]:.0f} mm',
                   ha='center', va='center', fontsize=7)
    front.annotate('', (0, 5.2), (0, 4.6), arrowprops=dict(arrowstyle='<-'))
    front.text(0.15, 4.8, "12 o'clock, beta = 0 (widest side)", fontsize=7)
    front.text(-4.9, 0.2, 'left, +y\n(beta = 90)', fontsize=7, ha='center')
    front.set_aspect('equal')
    front.set_xlim(-5.6, 5.6)
    front.set_ylim(-5.0, 5.6)
    front.set_xticks([])
    front.set_yticks([])
    front.set_title('Looking forward: $\\Delta r_i$ of cylinders 1, 4, 11, 18, 25')
    front.legend(loc='lower center', fontsize=7)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT, dpi=110)
    print(f'wrote {OUT}')


if __name__ == '__main__':
    main()
