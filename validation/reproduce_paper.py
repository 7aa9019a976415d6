"""Reproduce the paper's Sections 5-6 (Figs. 7-13) from shield_ik_core, with the virtual prototype.

Writes ``docs/validation.md`` and the PNG figures in ``docs/figures/``. Every number in the report
is computed here, on the configured machine (default: the paper's), in a few minutes:

    PYTHONPATH=src/shield_ik_core .venv/bin/python -m validation.reproduce_paper

The core gives the curves; the MuJoCo virtual prototype (``validation.virtual_prototype``) gives
the markers, sampled every 1 s as the paper's ADAMS run was (Sec. 4.2 (f)).
"""

import argparse
import math
import pathlib
import sys
import time

import numpy as np

from shield_ik_core import (default_machine, load_parameters, default_config_path,
                            machine_from_parameters, paper_stroke_accelerations)
from shield_ik_core.trajectories import PAPER_ATTITUDE_DEG, paper_trajectory
from shield_ik_core.workspace import plot_envelope, workspace_envelope

from .virtual_prototype import (format_table, ModelSettings, QUANTITIES, reference_trajectories,
                                run_comparison)

ROOT = pathlib.Path(__file__).resolve().parents[1]
PICKS = (4, 11, 18, 25)             # the paper's Figs. 10 and 12 (1-based)
PAPER_TOLERANCE = 1e-3              # "within 0.1 %" (Sec. 6)
#: A bias below this fraction of the peak (a hundredth of the paper's 0.1 %) is far too small
#: to be the "slightly larger" that the paper's 0.1 % comparison could see.
RESOLVABLE_BIAS = 1e-2 * PAPER_TOLERANCE
#: Samples whose |value| is below this fraction of the peak are left out of orderings and sign
#: counts (at t = 0 every acceleration, at 50 s every velocity is zero).
ACTIVE_FRACTION = 1e-2
#: A sign that holds at this fraction of the active samples counts as one-signed.
ONE_SIGNED = 0.99


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _member_means(solution, values):
    """Group means of per-cylinder ``values`` (..., n) that the core does not average.

    The core gives group means of its own strokes and velocities only; the prototype's strokes
    and the magnitudes of the accelerations need the same averaging over ``machine.groups``.
    It is checked against ``solution.group_mean_strokes`` so that the two cannot drift apart.
    """
    machine = solution.machine
    members = [np.asarray(m) - 1 for m in machine.groups.values()]
    check = np.stack([solution.strokes[..., m].mean(axis=-1) for m in members], axis=-1)
    if not np.allclose(check, solution.group_mean_strokes, rtol=0.0, atol=1e-12):
        raise AssertionError('group averaging differs from IKSolution.group_mean_strokes')
    return np.stack([values[..., m].mean(axis=-1) for m in members], axis=-1)


def _clock_distance_deg(a_deg, b_deg):
    """Angle between two clock angles (deg, 0..180)."""
    return np.abs((np.asarray(a_deg) - b_deg + 180.0) % 360.0 - 180.0)


def _turn_clock_deg(rotation):
    """Clock angle (deg from 12 o'clock toward +y) toward which the shield axis R e_x leans."""
    axis = rotation[:, 0]
    return float(np.degrees(np.arctan2(axis[1], axis[2])) % 360.0)


def _pick_order(values, picks):
    """Per sample, the picked cylinders with the smallest and largest value.

    ``values`` (N, n); returns (active, lowest, highest): a mask of the samples where
    every pick is above ``ACTIVE_FRACTION`` of the picks' peak magnitude, and the 1-based
    cylinder numbers (N,) of the smallest and largest value.
    """
    sub = values[:, [k - 1 for k in picks]]
    active = np.abs(sub).min(axis=1) > ACTIVE_FRACTION * np.abs(sub).max()
    picks = np.asarray(picks)
    return active, picks[np.argmin(sub, axis=1)], picks[np.argmax(sub, axis=1)]


def ordering_verdict(values, picks, low, high):
    """Check the paper's "No. ``low`` minimal, No. ``high`` maximal" among ``picks``.

    ``values`` (N, n) over time; only the samples where every pick exceeds ``ACTIVE_FRACTION``
    of the picks' peak magnitude count. Returns (verdict, description, count, reversed_all):
    True if the order holds algebraically at every counted sample, 'holds in magnitude' if it
    holds for |values| and every value is negative, else False; ``reversed_all`` if No.
    ``high`` is minimal and No. ``low`` maximal at every counted sample.
    """
    active, lo, hi = _pick_order(values, picks)
    _, m_lo, m_hi = _pick_order(np.abs(values), picks)         # same active samples
    algebraic = np.mean(((lo == low) & (hi == high))[active])
    rev = np.mean(((lo == high) & (hi == low))[active])
    magnitude = np.mean(((m_lo == low) & (m_hi == high))[active])
    negative = bool(np.all(values[active][:, [k - 1 for k in picks]] < 0))
    n = len(picks)
    if algebraic == 1.0:
        verdict, what = True, f'No. {low} minimal and No. {high} maximal at every one'
    elif magnitude == 1.0 and negative:
        verdict = 'holds in magnitude'
        what = (f'|No. {low}| minimal and |No. {high}| maximal at every one, all {n} picks '
                f'negative, so algebraically reversed (No. {low} the largest)')
    elif rev == 1.0:
        verdict = False
        what = f'reversed at every one: No. {high} minimal, No. {low} maximal'
    else:
        verdict = False
        what = (f'the claimed order at {100 * algebraic:.0f} %, in magnitude at '
                f'{100 * magnitude:.0f} %, reversed at {100 * rev:.0f} %')
    return verdict, what, int(active.sum()), bool(rev == 1.0)


def bias_verdict(fraction, relative):
    """Verdict on Sec. 6's "simulation slightly larger than theory in velocity and acceleration".

    ``fraction`` and ``relative`` map 'velocities' and 'accelerations' to the share of samples
    with |sim| > |core| and the mean excess relative to the peak (see :func:`_bias`). True if
    both are one-signed and at least ``RESOLVABLE_BIAS``; 'reproduced in sign, not in size' if
    one-signed but smaller; False if both are one-signed the other way; else 'not reproduced'.
    """
    quantities = ('velocities', 'accelerations')
    if all(fraction[q] >= ONE_SIGNED for q in quantities):
        size = max(relative[q] for q in quantities)
        return True if size >= RESOLVABLE_BIAS else 'reproduced in sign, not in size'
    if all(fraction[q] <= 1 - ONE_SIGNED for q in quantities):
        return False
    return 'not reproduced'


def _bias(comparison, quantity, reference='accelerations'):
    """How one-signed "simulation larger than theory" is on a comparison.

    Returns (fraction, relative): the fraction of the active samples (|core| above
    ``ACTIVE_FRACTION`` of the cylinder's peak) where |sim| > |core|, and the mean of
    (sim - core) sign(core) over them divided by the peak |core|.
    """
    core = comparison.core[quantity if quantity in comparison.core else reference]
    diff = (comparison.sim[quantity] - core) * np.sign(core)
    active = np.abs(core) > ACTIVE_FRACTION * np.abs(core).max(axis=0)
    return float(np.mean(diff[active] > 0)), float(diff[active].mean() / np.abs(core).max())


def _group_colour(machine):
    colours = dict(zip(machine.group_names, ('tab:blue', 'tab:orange', 'tab:green', 'tab:red',
                                             'tab:purple', 'tab:brown')))
    out = []
    for i in range(machine.cylinder_count):
        name = next(g for g, m in machine.groups.items() if i + 1 in m)
        out.append(colours.get(name, 'grey'))
    return out, colours


class Report:
    """Collects Markdown text and figures."""

    def __init__(self, docs):
        self.docs = docs
        self.figures = docs / 'figures'
        self.figures.mkdir(parents=True, exist_ok=True)
        self.lines = []
        self.written = []

    def add(self, text=''):
        """Append one Markdown line."""
        self.lines.append(text)

    def figure(self, fig, name, caption):
        """Save ``fig`` as ``figures/name`` and reference it with ``caption``."""
        path = self.figures / name
        fig.savefig(path, dpi=110)
        _plt().close(fig)
        self.written.append(path)
        self.add(f'![{caption}](figures/{name})')
        self.add('')
        self.add(f'*{caption}*')
        self.add('')

    def check(self, claim, holds, detail):
        """One row of the findings table; ``holds`` is True, False or a verdict string."""
        mark = 'holds' if holds is True else ('does not hold' if holds is False else holds)
        claim, detail = (text.replace('|', '\\|') for text in (claim, detail))   # |x| in cells
        self.add(f'| {claim} | **{mark}** | {detail} |')


def _fit(x, y):
    """Least-squares line: slope, intercept and the largest deviation from it."""
    slope, intercept = np.polyfit(x, y, 1)
    residual = y - (slope * x + intercept)
    return float(slope), float(intercept), float(np.max(np.abs(residual)))


def _study_text(study):
    """What the residual study shows, in numbers (``study`` as built in :func:`main`)."""
    by = dict(study)
    base = study[0][1].differences

    def ratio(label, quantity):
        return by[label].differences[quantity].max_rel / base[quantity].max_rel

    base_soft = 1.0 - study[0][1].settings.impedance
    soft = []
    for d in (0.999, 0.99):
        label = f'RK4, dt 1 ms, solimp {d}'
        soft.append(f'{(1 - d) / base_soft:.0f} times larger (solimp {d}) gives stroke '
                    f'differences x{ratio(label, "strokes"):.1f}, velocity '
                    f'x{ratio(label, "velocities"):.1f}, qacc '
                    f'x{ratio(label, "accelerations"):.1f}')
    out = ['Softer constraints: 1 - solimp ' + ' and '.join(soft) + '.']
    dts = [(f'RK4, dt {k} ms', k) for k in (2, 5)]
    out.append('With RK4 the time step acts through the default time constant tc = 10 dt: '
               + ' and '.join(f'dt {k} ms (tc^2 x{k * k}) gives strokes '
                              f'x{ratio(label, "strokes"):.1f}, qacc '
                              f'x{ratio(label, "accelerations"):.2f}' for label, k in dts)
               + ', so the closure sag grows as tc^2 while the accelerations '
               + ('do not change.' if all(abs(ratio(label, 'accelerations') - 1) < 0.2
                                          for label, _ in dts) else 'change too.'))
    euler = by['semi-implicit Euler, dt 1 ms']
    amax = float(np.abs(euler.core['accelerations']).max())
    dt = euler.settings.timestep_s
    lag = euler.differences['velocities'].max_abs / (amax * dt / 2)
    out.append(f'Semi-implicit Euler: velocity error {euler.differences["velocities"].max_abs:.1e}'
               f' m/s against a dt / 2 = {amax * dt / 2:.1e} m/s (largest |a| on the window)'
               + ('; its velocities lag the positions by half a step.' if 0.5 < lag < 2.0
                  else '.'))
    stiff = 'RK4, dt 1 ms, solref 2 ms'
    out.append(f'A stiffer solref (2 ms) changes strokes x{ratio(stiff, "strokes"):.2f}, '
               f'velocities x{ratio(stiff, "velocities"):.1f}, qacc '
               f'x{ratio(stiff, "accelerations"):.0f}'
               + (': its damping 2 / tc multiplies small velocity residuals into `qacc`.'
                  if ratio(stiff, 'accelerations') > 2 else '.'))
    return ' '.join(out)


def _bias_analysis(comparison, study):
    """Sign and size of "simulation larger than theory" (Sec. 6) on one run, with its cause.

    ``study`` is the residual study of :func:`main`: the cause is constraint softness if the
    stroke difference is the closure sag and every difference scales with 1 - solimp there.

    Returns a dict with the fractions and relative sizes, the Sec. 6 ``verdict`` (True, False
    or a string) and its ``evidence``, and a paragraph ``text``.
    """
    s = comparison.settings
    frac, rel = {}, {}
    for q in ('strokes', 'velocities', 'accelerations', 'fd_accelerations'):
        frac[q], rel[q] = _bias(comparison, q)
    t = comparison.times
    tc = s.solref_timeconst_s
    late = t > 10.0 * tc                          # past any start-up transient
    a = comparison.core['accelerations'][late]
    ds = (comparison.sim['strokes'] - comparison.core['strokes'])[late]
    da = (comparison.sim['accelerations'] - comparison.core['accelerations'])[late]
    sag = float(np.sum(ds * -a) / np.sum(a * a))                  # ds = sag * (-a), s^2
    sag_res = float(np.abs(ds - sag * -a).max() / np.abs(ds).max())
    gain = float(np.sum(da * a) / np.sum(a * a))                  # da = gain * a
    gain_res = float(np.abs(da - gain * a).max() / np.abs(da).max())
    jerk = np.gradient(comparison.core['accelerations'], t, axis=0)[late]
    dv = (comparison.sim['velocities'] - comparison.core['velocities'])[late]
    rate_res = float(np.abs(dv - sag * -jerk).max() / np.abs(dv).max())
    active = np.abs(a) > ACTIVE_FRACTION * np.abs(a).max(axis=0)
    negative = float(np.mean(a[active] < 0))
    predicted = (1.0 - s.impedance) * tc ** 2
    pct = {q: f'{100 * f:.2f} %' for q, f in frac.items()}

    orders = {q: math.log10(PAPER_TOLERANCE / max(abs(r), 1e-300)) for q, r in rel.items()}
    verdict = bias_verdict(frac, rel)

    text = [f'**Bias.** On the Eq. 37 run the simulated magnitude is larger than the core\'s at '
            f'{pct["strokes"]} of the samples in stroke, {pct["velocities"]} in velocity and '
            f'{pct["accelerations"]} in acceleration (qacc), by {rel["strokes"]:.1e}, '
            f'{rel["velocities"]:.1e} and {rel["accelerations"]:.1e} of the peak on average '
            f'(samples above {100 * ACTIVE_FRACTION:g} % of the cylinder\'s peak).']
    if sag_res < 0.1:
        text.append(
            f'The stroke difference is the closure sag: it is {sag:.2e} s^2 x (-a), a the '
            f'core\'s stroke acceleration (the fit leaves {100 * sag_res:.1f} % of the largest '
            f'difference), against (1 - solimp) tc^2 = {predicted:.1e} s^2. The solver '
            'realises only the fraction solimp of the constraint acceleration, so each rod '
            'tip trails its shield point by the unrealised part, held by the stabilisation '
            'stiffness 1 / tc^2'
            + (f'; the core\'s accelerations are negative at {100 * negative:.1f} % of the '
               'samples (the extension decelerates), so the rods run ahead and the strokes '
               'read long.' if negative >= ONE_SIGNED else '.'))
    else:
        text.append(f'The stroke difference is not proportional to the acceleration (a fit '
                    f'to (-a) leaves {100 * sag_res:.0f} % of it).')
    text.append(
        'The velocity difference ' + (f'is the sag\'s rate, {sag:.2e} s^2 x (-jerk) (the fit '
                                      f'leaves {100 * rate_res:.1f} %).' if rate_res < 0.1 else
                                      'is one-signed too, but not the sag\'s rate alone (sag x '
                                      f'(-jerk) leaves {100 * rate_res:.0f} % of it).'))
    if gain_res < 0.1:
        text.append(
            f'qacc is (1 + {gain:.2e}) times the core\'s a (the fit leaves '
            f'{100 * gain_res:.1f} %),'
            f' while the central difference of the simulator\'s own qvel is larger at only '
            f'{pct["fd_accelerations"]} of the samples (mean {rel["fd_accelerations"]:+.1e} of '
            'the peak)'
            + (': the acceleration bias is in the solver\'s reported acceleration at the '
               'recorded state, not in the motion.' if abs(frac['fd_accelerations'] - 0.5) < 0.1
               else '.'))
    base, softer = study[0][1], dict(study)['RK4, dt 1 ms, solimp 0.999']
    factor = (1.0 - softer.settings.impedance) / (1.0 - base.settings.impedance)
    scaling = {q: softer.differences[q].max_rel / base.differences[q].max_rel
               for q in ('strokes', 'velocities', 'accelerations')}
    scales = all(0.5 * factor < r < 2.0 * factor for r in scaling.values())
    text.append(f'In the residual study {factor:.0f} times more softness multiplies the stroke, '
                'velocity and acceleration differences by ' + ', '.join(
                    f'{r:.1f}' for r in scaling.values()) + '.')
    cause = ('from constraint softness' if sag_res < 0.1 and scales
             else 'of unexplained origin')
    if verdict == 'reproduced in sign, not in size':
        tail = (f'The paper\'s Sec. 6 finds ADAMS "slightly larger" than the theory in velocity '
                "and acceleration and blames the spherical joints' size. The sign is reproduced "
                f'here, {cause}, but at {rel["velocities"]:.1e} of the peak in velocity and '
                f'{rel["accelerations"]:.1e} in acceleration, {orders["velocities"]:.0f} and '
                f'{orders["accelerations"]:.0f} orders of magnitude below the paper\'s 0.1 %: '
                'the prototype has point joints, like the theory, so a bias large enough for '
                'the paper to see cannot come from the kinematics the two models share.')
        evidence = (f'|sim| > |core| at {pct["velocities"]} (velocity) and '
                    f'{pct["accelerations"]} (acceleration, qacc) of the samples; mean '
                    f'signed differences {comparison.differences["velocities"].mean_signed:+.1e}'
                    f' m/s, {comparison.differences["accelerations"].mean_signed:+.1e} m/s^2'
                    + (' (a < 0, so a negative difference is a larger magnitude)'
                       if negative >= ONE_SIGNED else '') + ', '
                    f'i.e. {rel["velocities"]:.1e} and {rel["accelerations"]:.1e} of the peak, '
                    f'{cause}; the paper\'s visible bias cannot come from the kinematics '
                    '(point joints in both models; it blames the joints\' size)')
    else:
        tail = (f'The paper\'s Sec. 6 finds ADAMS "slightly larger" than the theory; here the '
                f'verdict is: {verdict}.')
        evidence = (f'|sim| > |core| at {pct["velocities"]} (velocity) and '
                    f'{pct["accelerations"]} (acceleration) of the samples, '
                    f'{rel["velocities"]:.1e} and {rel["accelerations"]:.1e} of the peak')
    text.append(tail)
    return {'fraction': frac, 'relative': rel, 'sag_s2': sag, 'verdict': verdict,
            'evidence': evidence, 'text': ' '.join(text)}


#: Start-up window (s) over which the assembly transient of the prototype is measured.
TRANSIENT_WINDOW_S = 0.2


def _start_transient_text(machine, runs, comparisons, test_window=('steering', 2e-3, 2.0, 6.0)):
    """The start-up transient, stated from the data: each run's target acceleration and stroke
    accelerations at its first sample, and the acceleration difference during and after the
    first 0.2 s, for the reference runs and for a window like the test's."""
    def vector(x):
        return '(' + ', '.join(f'{v + 0.0:.2g}' for v in x) + ')'      # + 0.0: no '-0'

    starts = []
    for name, (trajectory, _) in runs.items():
        first = trajectory(np.array([0.0]))
        starts.append(f'{name} a = {vector(first.accelerations[0])} m/s^2, alpha = '
                      f'{vector(first.angular_accelerations[0])} rad/s^2')
    run, dt, duration, start = test_window
    window = run_comparison(machine, run, dt, duration, start_s=start)
    label = (f'the window {run} {start:g}-{start + duration:g} s (dt {1e3 * dt:g} ms, as in '
             'the test)')
    cases = list(comparisons.items()) + [(label, window)]

    def first_stroke_acceleration(c):
        acc = np.abs(c.core['accelerations'])
        return f'{acc[0].max() / acc.max():.1e}'

    def early_and_late(c):
        diff = c.differences['accelerations'].over_time_abs
        peak = np.abs(c.core['accelerations']).max()
        early = c.times - c.times[0] <= TRANSIENT_WINDOW_S
        return (f'{diff[early].max() / peak:.1e} in the first {TRANSIENT_WINDOW_S:g} s, '
                f'{diff[~early].max() / peak:.1e} after')

    return ('The assembly gives a consistent initial position and velocity but not the small '
            'closure sag that the softness needs under load, so a run shows a start-up transient '
            'in `qacc` that decays with the solref time constant, in proportion to the stroke '
            'accelerations at its first sample. Target acceleration at the first sample: '
            + '; '.join(starts) + '. Largest stroke acceleration at the first sample, relative '
            'to the peak: ' + ', '.join(f'{name} {first_stroke_acceleration(c)}'
                                        for name, c in cases)
            + '. Largest acceleration difference over cylinders, relative to the peak: '
            + '; '.join(f'{name} {early_and_late(c)}' for name, c in cases) + '.')


def _workspace_text(machine, radius, envelopes):
    """Summary of the workspace envelopes in numbers (``envelopes`` as built in :func:`main`)."""

    def span(env):
        r = np.degrees(env.radius_rad)
        return f'{r.min():.2f} to {r.max():.2f} deg ({", ".join(sorted(set(env.limits)))})'

    default, free = envelopes['default'], envelopes['no sway limit']
    mid = default[len(default) // 2]
    mid_min = float(np.degrees(mid.radius_rad.min()))
    out = [f'With the assumed {machine.max_sway_angle_deg:g} deg cone of the spherical joints '
           f'the reachable attitude at mid-stroke ({mid.advance_m:g} m) is {span(mid)}'
           + (' -- the shield axis tilts against the nearly axial cylinders' if
              set(mid.limits) == {'shield_sway'} else '')
           + f'; R0 sin({mid_min:.1f} deg) = {radius * math.sin(math.radians(mid_min)):.2f} m '
           'is the stroke change such a tilt causes at the rim, so near the ends of the stroke '
           'the strokes can bind first: ' + '; '.join(
               f'at {env.advance_m:g} m {span(env)}' for env in default if env is not mid)
           + '.']
    fmid = free[len(free) // 2]
    single = math.degrees(math.asin(min(1.0, fmid.advance_m / radius)))
    out.append(f'Without the sway limit: at mid-stroke {span(fmid)}, against asin('
               f'{fmid.advance_m:g} / {radius:g}) = {single:.1f} deg for one cylinder reaching '
               'the end of its stroke; ' + '; '.join(
                   f'at {env.advance_m:g} m {span(env)}' for env in free if env is not fmid)
               + '.')
    return ' '.join(out)


def main(argv=None):
    """Run the simulations, write the figures and docs/validation.md; returns 0."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--dt', type=float, default=1e-3, help='simulation time step (s)')
    parser.add_argument('--docs', default=str(ROOT / 'docs'), help='output folder')
    parser.add_argument('--quick', action='store_true',
                        help='short simulations (for trying the script, not for the report)')
    args = parser.parse_args(argv)
    started = time.perf_counter()
    plt = _plt()
    machine = default_machine()
    report = Report(pathlib.Path(args.docs))
    runs = reference_trajectories(machine)
    n = machine.cylinder_count

    # ------------------------------------------------------------- virtual prototype runs
    comparisons = {}
    for name, (_, duration) in runs.items():
        comparisons[name] = run_comparison(machine, name, args.dt,
                                           5.0 if args.quick else duration)
        print(f'{name}: simulated {comparisons[name].times[-1]:g} s in '
              f'{comparisons[name].wall_time_s:.1f} s', file=sys.stderr)
    paper_cmp = comparisons['paper']
    stride = int(round(1.0 / args.dt))                            # sim markers every 1 s
    sim_t = paper_cmp.times[::stride]
    sim = {k: v[::stride] for k, v in paper_cmp.sim.items()}

    # Residual study: what sets the remaining difference (short steering window).
    study = []
    window = dict(duration_s=1.0 if args.quick else 10.0, start_s=0.0)
    for label, dt, settings in (
            ('RK4, dt 1 ms, solimp 0.9999 (report setting)', 1e-3, ModelSettings()),
            ('RK4, dt 2 ms', 2e-3, ModelSettings()),
            ('RK4, dt 5 ms', 5e-3, ModelSettings()),
            ('RK4, dt 1 ms, solimp 0.999', 1e-3, ModelSettings(impedance=0.999)),
            ('RK4, dt 1 ms, solimp 0.99', 1e-3, ModelSettings(impedance=0.99)),
            ('RK4, dt 1 ms, solref 2 ms', 1e-3, ModelSettings(timeconst_s=2e-3)),
            ('semi-implicit Euler, dt 1 ms', 1e-3, ModelSettings(integrator='Euler'))):
        c = run_comparison(machine, 'steering', dt, settings=settings, **window)
        study.append((label, c))

    # ------------------------------------------------------------- core solutions
    t = np.arange(0.0, 50.0 + 1e-9, 0.1)
    traj = runs['paper'][0](t)
    sol = traj.solve(machine)
    advance = traj.positions[:, 0] - machine.retracted_position()[0]
    gm = sol.group_mean_strokes
    names = machine.group_names
    colours, group_colours = _group_colour(machine)
    sim_gm = _member_means(sol, sim['strokes'])
    start = machine.retracted_position()
    sim_adv = paper_trajectory(sim_t, start_position=start).positions[:, 0] - start[0]
    # Direction the shield axis turns toward (Eq. 37 run, assumed attitude), at 50 s.
    turn_deg = _turn_clock_deg(traj.rotations[-1])
    clock = machine.clock_angles_deg

    # Geometry of the groups (Fig. 9 prediction): mean cos and sin of the clock angles.
    beta = np.radians(machine.clock_angles_deg)
    cos_g = {g: float(np.mean(np.cos(beta[np.asarray(m) - 1]))) for g, m in machine.groups.items()}
    sin_g = {g: float(np.mean(np.sin(beta[np.asarray(m) - 1]))) for g, m in machine.groups.items()}
    radius = float(np.mean(np.linalg.norm(machine.shield_points[:, 1:], axis=1)))

    head = report.add
    head('# Validation: virtual prototype and reproduction of the paper\'s results')
    head('')
    head('Generated by `validation/reproduce_paper.py` (do not edit by hand; rerun it: '
         '`PYTHONPATH=src/shield_ik_core .venv/bin/python -m validation.reproduce_paper`). '
         'Machine: the default configuration (the paper\'s Table 1 machine, 27 cylinders, '
         f'R0 = {radius:g} m, with the assumed closed length and limits of '
         '`paper_machine.yaml`).')
    head('')
    worst = {q: max(c.differences[q].max_rel for c in comparisons.values()) for q in QUANTITIES}
    headline = (f'Virtual prototype (MuJoCo {__import__("mujoco").__version__}) vs '
                f'shield_ik_core on the Eq. 37 run and the steering manoeuvre: max relative '
                f'stroke difference {worst["strokes"]:.1e}, velocity '
                f'{worst["velocities"]:.1e}, acceleration {worst["accelerations"]:.1e} '
                f'(of each cylinder\'s peak) -- against the paper\'s 0.1 % (1e-3).')
    head(f'**Headline.** {headline}')
    head('')
    head('## Assumptions and what is missing')
    head('')
    head(f'* **Attitude profile of the Eq. 37 run (assumed).** The paper gives only the '
         f'position (Eq. 37); its Fig. 6 (the target pose parameters) is not in the text. We '
         f'assume roll = 0 and pitch = -{PAPER_ATTITUDE_DEG:.4f} deg x s(t), yaw = '
         f'+{PAPER_ATTITUDE_DEG:.4f} deg x s(t) with s(t) = sin(pi t / 100): the axis turns up '
         f'and to the left toward the chord of the path (atan(0.025 / 1.5)), in proportion to '
         f'the advance, so that groups A (top) and B (left) get the smaller strokes as the '
         f'paper reports. Angular velocity and acceleration come from the Euler-rate maps '
         f'(Eq. 28, 35). Every attitude-dependent number below depends on this assumption.')
    head('* **Closed length, limits** are assumptions of `paper_machine.yaml` (the paper gives '
         'neither). Strokes, velocities and accelerations of the Eq. 37 run do not depend on the '
         'closed length to first order.')
    head('* The paper\'s figures are images we do not have; its numbers cannot be compared '
         'value by value, only its stated findings (checked below).')
    head('')

    # ------------------------------------------------------------- VP section
    head('## 1. Virtual prototype agreement')
    head('')
    head('The MuJoCo model is generated from the `Machine` (`validation/virtual_prototype.py`):'
         ' the ring is the world; per cylinder a sleeve on a ball joint at A_i and a rod on a '
         'slide joint along the sleeve axis, whose tip is closed onto the shield point B_i by '
         'a `connect` equality constraint; the shield is a free body driven along the target '
         '(its pose and twist set each step, a feed-forward force and torque evaluated at '
         'every RK4 stage give it the target acceleration; "general point motion"). Gravity '
         'and contacts are off; cylinders 1 kg, shield 1e6 kg. The cylinders move by MuJoCo\'s '
         'own constrained dynamics; the slide joints\' `qpos`, `qvel`, `qacc` are the measured '
         'stroke, velocity and acceleration (the rod tip sits at the closed length from A_i at '
         'zero slide, so `qpos` is the stroke without offset). Only the initial state is '
         'assembled, from MuJoCo\'s own site positions and constraint Jacobian.')
    head('')
    s = paper_cmp.settings
    head(f'Settings: time step {s.timestep_s * 1e3:g} ms, integrator {s.integrator}, '
         f'equality solref ({s.solref_timeconst_s * 1e3:g} ms, {s.dampratio:g}), '
         f'solimp {s.impedance}, Newton solver, tolerance {s.tolerance:g}. Relative '
         'differences are divided by the peak |value| of the same cylinder over the run. '
         '"FD of sim qvel" is the central difference of the simulator\'s own velocities, a '
         'cross-check of `qacc`.')
    head('')
    head(format_table({'Eq. 37 (0-50 s)': comparisons['paper'],
                       'steering (0-60 s)': comparisons['steering']}))
    head('')
    for name, c in comparisons.items():
        head(f'* {name}: {len(c.times)} samples, largest closure error (rod tip to shield '
             f'point) {c.closure_error_m:.1e} m, {c.wall_time_s:.0f} s wall time.')
    head('')
    head('**What sets the residual.** The differences are not from the time step but from '
         'constraint softness: MuJoCo realises only the fraction d = solimp (at most 0.9999) '
         'of the reference constraint acceleration, so the closure sags by about '
         '(1 - d) a tc^2 and the stabilisation (time constant tc = solref) pulls it back. '
         'Short runs (steering manoeuvre, 0-10 s):')
    head('')
    head('| setting | stroke rel | velocity rel | acceleration rel (qacc) | closure error (m) |')
    head('|---|---|---|---|---|')
    for label, c in study:
        d = c.differences
        head(f'| {label} | {d["strokes"].max_rel:.1e} | {d["velocities"].max_rel:.1e} | '
             f'{d["accelerations"].max_rel:.1e} | {c.closure_error_m:.1e} |')
    head('')
    head(_study_text(study))
    head('')
    bias = _bias_analysis(paper_cmp, study)
    head(bias['text'])
    head('')
    head(_start_transient_text(machine, runs, comparisons))
    head('')
    fig, axes = plt.subplots(1, 2, figsize=(12, 4), constrained_layout=True)
    for ax, (name, c) in zip(axes, comparisons.items()):
        for q in QUANTITIES + ('fd_accelerations',):
            ax.semilogy(c.times, np.maximum(c.differences[q].over_time_abs, 1e-18),
                        lw=0.8, label=q.replace('_', ' '))
        ax.set(xlabel='time (s)', ylabel='max |sim - core| over cylinders (SI)',
               title=f'{name} run')
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(fontsize=8)
    report.figure(fig, 'vp_differences.png', 'Virtual prototype minus core, worst cylinder, '
                  'over time (m, m/s, m/s^2).')
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.8), constrained_layout=True, sharey=True)
    for ax, (name, c) in zip(axes, comparisons.items()):
        width = 0.2
        for k, q in enumerate(QUANTITIES + ('fd_accelerations',)):
            ax.bar(np.arange(1, n + 1) + (k - 1.5) * width,
                   np.maximum(c.differences[q].per_cylinder_rel, 1e-16), width,
                   label=q.replace('_', ' '))
        ax.axhline(PAPER_TOLERANCE, color='k', ls='--', lw=0.8, label="paper's 0.1 %")
        ax.set_yscale('log')
        ax.set(xlabel='cylinder', title=f'{name} run')
        ax.set_xticks(np.arange(1, n + 1))
        ax.tick_params(axis='x', labelsize=7)
        ax.grid(True, axis='y', alpha=0.3)
    axes[0].set_ylabel('max |sim - core| / peak |core|')
    axes[1].legend(fontsize=7, ncol=2)
    report.figure(fig, 'vp_per_cylinder.png', 'Virtual prototype minus core per cylinder, '
                  'relative to the cylinder\'s peak, against the paper\'s 0.1 %.')
    st = comparisons['steering']
    fig, axes = plt.subplots(1, 3, figsize=(15, 4), constrained_layout=True)
    every = int(round(0.5 / args.dt))
    for k in (1, 8, 14, 21):
        for ax, q, scale in zip(axes, QUANTITIES, (1e3, 1e3, 1e3)):
            line, = ax.plot(st.times, scale * st.core[q][:, k - 1], lw=1, label=f'No. {k} core')
            ax.plot(st.times[::every], scale * st.sim[q][::every, k - 1], '.',
                    color=line.get_color(), ms=3)
    for ax, label in zip(axes, ('stroke (mm)', 'velocity (mm/s)', 'acceleration (mm/s$^2$)')):
        ax.set(xlabel='time (s)', ylabel=label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    report.figure(fig, 'steering_manoeuvre.png', 'Steering manoeuvre (pitch +-1.5 deg, yaw '
                  '+-1.5 deg weaving, 0.02 m/s advance): core (lines) and virtual prototype '
                  '(dots every 0.5 s) for cylinders 1, 8, 14, 21.')

    # ------------------------------------------------------------- Fig. 7
    head('## 2. The paper\'s figures')
    head('')
    head('Lines: shield_ik_core on the Eq. 37 run (0.1 s samples). Markers: the virtual '
         'prototype every 1 s.')
    head('')
    head('### Fig. 7: group mean strokes against the advance')
    head('')
    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    fits = {}
    # Prediction (first order): mean_g = X + R0 (pitch cbar_g - yaw sbar_g), and the assumed
    # attitude is proportional to the advance X: slope = 1 + R0 (p50 cbar_g - y50 sbar_g) / 1.5.
    p50, y50 = -math.radians(PAPER_ATTITUDE_DEG), math.radians(PAPER_ATTITUDE_DEG)
    for g, name in enumerate(names):
        fits[name] = _fit(advance, gm[:, g])
        predicted = 1 + radius * (p50 * cos_g[name] - y50 * sin_g[name]) / 1.5
        fits[name] = fits[name] + (predicted,)
        c = group_colours[name]
        ax.plot(1e3 * advance, 1e3 * gm[:, g], color=c, label=f'group {name} '
                f'(slope {fits[name][0]:.5f})')
        ax.plot(1e3 * sim_adv, 1e3 * sim_gm[:, g], 'o', color=c, mfc='none', ms=4)
    ax.set(xlabel='advance distance (mm)', ylabel='group mean stroke (mm)',
           title='Fig. 7: group mean strokes (lines core, circles prototype)')
    ax.grid(True, alpha=0.3)
    ax.legend()
    report.figure(fig, 'fig07_group_mean_strokes.png', 'Fig. 7 reproduced: mean stroke of '
                  'each group against the advance distance.')
    head('| group | members | fitted slope | predicted slope | max deviation from the line |')
    head('|---|---|---|---|---|')
    for name in names:
        slope, intercept, dev, pred = fits[name]
        head(f'| {name} | {machine.groups[name]} | {slope:.6f} | {pred:.6f} | '
             f'{dev * 1e3:.4f} mm |')
    head('')
    head('Prediction: to first order the stroke of cylinder i is X + R0 (pitch cos b_i - yaw '
         'sin b_i) (b the clock angle), so a group mean is X + R0 (pitch cbar_g - yaw sbar_g) '
         'with cbar, sbar the mean cos and sin over the group. With an attitude proportional '
         'to the advance (our assumption) the relation is linear with slope '
         '1 + R0 (pitch_50 cbar_g - yaw_50 sbar_g) / 1.5 m. **The linearity of Fig. 7 is '
         'therefore a consequence of the attitude being proportional to the advance**, which '
         'the paper\'s (missing) Fig. 6 must also have had; the lateral offsets y = z = 25 mm '
         'enter only at second order (tens of micrometres).')
    head('')

    # ------------------------------------------------------------- Fig. 8
    head('### Fig. 8: stroke distribution at 50 s')
    head('')
    final = sol.strokes[-1]
    reference = advance[-1]
    fig = plt.figure(figsize=(13, 5), constrained_layout=True)
    ax = fig.add_subplot(1, 2, 1)
    idx = np.arange(1, n + 1)
    ax.bar(idx, 1e3 * (final - reference), color=colours)
    if sim_t[-1] >= 50.0 - 1e-9:
        ax.plot(idx, 1e3 * (sim['strokes'][-1] - reference), 'k.', label='prototype')
    ax.set(xlabel='cylinder', ylabel=f'stroke - advance {1e3 * reference:.0f} mm (mm)',
           title='Fig. 8: strokes at 50 s relative to the advance')
    ax.set_xticks(idx)
    ax.tick_params(axis='x', labelsize=7)
    ax.grid(True, alpha=0.3)
    ax.legend(handles=[plt.Rectangle((0, 0), 1, 1, color=c) for c in group_colours.values()]
              [:len(names)], labels=[f'group {g}' for g in names], fontsize=8)
    ax = fig.add_subplot(1, 2, 2, projection='polar')
    # Looking forward: 12 o'clock up, +y (left, counterclockwise numbering) to the left.
    ax.set_theta_zero_location('N')
    ax.set_theta_direction(1)
    theta = np.append(beta, beta[0])
    ax.plot(theta, 1e3 * np.append(final, final[0]), 'k-', lw=1)
    ax.scatter(beta, 1e3 * final, c=colours, s=25, zorder=3)
    ax.plot(np.linspace(0, 2 * np.pi, 200), np.full(200, 1e3 * reference), 'k:', lw=0.8)
    for i in range(n):
        ax.annotate(str(i + 1), (beta[i], 1e3 * final[i]), fontsize=6, xytext=(3, 3),
                    textcoords='offset points')
    ax.set_rlim(1e3 * final.min() - 15, 1e3 * final.max() + 5)
    ax.set_rlabel_position(292.5)
    ax.tick_params(axis='y', labelsize=7)
    ax.set_title('strokes (mm) around the ring, as seen looking forward\n'
                 '(dotted: the advance)', fontsize=9)
    report.figure(fig, 'fig08_stroke_distribution_50s.png', 'Fig. 8 reproduced: strokes at '
                  '50 s (mm), by cylinder and around the ring.')
    head('| group | min stroke (mm) | max stroke (mm) | mean (mm) | advance (mm) |')
    head('|---|---|---|---|---|')
    for g, name in enumerate(names):
        members = np.asarray(machine.groups[name]) - 1
        head(f'| {name} | {1e3 * final[members].min():.2f} | {1e3 * final[members].max():.2f} | '
             f'{1e3 * gm[-1, g]:.2f} | {1e3 * reference:.2f} |')
    head('')

    # ------------------------------------------------------------- Fig. 9
    head('### Fig. 9: attitude against group stroke differences')
    head('')
    g_index = {name: g for g, name in enumerate(names)}
    pitch, yaw = traj.euler[:, 1], traj.euler[:, 2]
    have_abcd = all(k in g_index for k in 'ABCD')
    if have_abcd:
        d_ac = gm[:, g_index['A']] - gm[:, g_index['C']]
        d_bd = gm[:, g_index['B']] - gm[:, g_index['D']]
        sim_d_ac = sim_gm[:, g_index['A']] - sim_gm[:, g_index['C']]
        sim_d_bd = sim_gm[:, g_index['B']] - sim_gm[:, g_index['D']]
        fit_p = _fit(d_ac, pitch)
        fit_y = _fit(d_bd, yaw)
        pred_p = 1.0 / (radius * (cos_g['A'] - cos_g['C']))
        pred_y = -1.0 / (radius * (sin_g['B'] - sin_g['D']))
        fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), constrained_layout=True)
        for ax, dx, sdx, ang, st_, fit, pred, label in (
                (axes[0], d_ac, sim_d_ac, pitch, sim_t, fit_p, pred_p, 'pitch vs A - C'),
                (axes[1], d_bd, sim_d_bd, yaw, sim_t, fit_y, pred_y, 'yaw vs B - D')):
            ax.plot(1e3 * dx, np.degrees(ang), label=f'core, fitted slope {fit[0]:.5f} rad/m')
            ax.plot(1e3 * sdx, np.degrees(np.interp(st_, t, ang)), 'o', mfc='none', ms=4,
                    label='prototype')
            ax.plot(1e3 * dx, np.degrees(pred * dx), 'k--', lw=0.8,
                    label=f'geometry: {pred:.5f} rad/m')
            ax.set(xlabel='group mean stroke difference (mm)', ylabel='angle (deg)',
                   title=f'Fig. 9: {label}')
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8)
        report.figure(fig, 'fig09_attitude_vs_group_differences.png', 'Fig. 9 reproduced: '
                      'pitch against mean(A) - mean(C), yaw against mean(B) - mean(D).')
        head('Derivation. To first order in the angles (zero roll) the x-component of R B_i is '
             'R0 (cos b_i sin(pitch) cos(yaw) - sin b_i sin(yaw)), and the lateral shift '
             'enters the strokes only at second order. So mean(A) - mean(C) = R0 sin(pitch) '
             'cos(yaw) (cbar_A - cbar_C) - R0 sin(yaw) (sbar_A - sbar_C). Groups A and C are '
             'symmetric about the vertical (sbar_A = sbar_C = 0), and B and D have equal '
             f'cbar (= {cos_g["B"]:.4f}: 27 cylinders, sectors centred on 93.3 and 266.7 deg), '
             'so the cross terms vanish and')
        head('')
        head(f'* pitch = (A - C) / (R0 (cbar_A - cbar_C)): slope 1 / ({radius:g} x '
             f'({cos_g["A"]:.4f} - ({cos_g["C"]:.4f}))) = **{pred_p:.5f} rad/m**; fitted '
             f'{fit_p[0]:.5f} rad/m (difference {100 * (fit_p[0] / pred_p - 1):+.3f} %);')
        head(f'* yaw = -(B - D) / (R0 (sbar_B - sbar_D)): slope -1 / ({radius:g} x '
             f'({sin_g["B"]:.4f} - ({sin_g["D"]:.4f}))) = **{pred_y:.5f} rad/m**; fitted '
             f'{fit_y[0]:.5f} rad/m (difference {100 * (fit_y[0] / pred_y - 1):+.3f} %).')
        head('')
        head('The slopes are set by the structure (R0 and the group memberships), as the paper '
             'says ("the slope of the curve was related to the structural parameters"); the '
             'remaining fraction of a percent is the second-order lateral and angular terms.')
        head('')

    # ------------------------------------------------------------- Figs. 10-13
    def time_figure(quantity, unit, fname, caption, title):
        fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
        for k in PICKS:
            line, = ax.plot(t, 1e3 * getattr(sol, quantity)[:, k - 1], label=f'No. {k}')
            ax.plot(sim_t, 1e3 * sim[quantity][:, k - 1], 'o', mfc='none', ms=4,
                    color=line.get_color())
        ax.set(xlabel='time (s)', ylabel=unit, title=title)
        ax.grid(True, alpha=0.3)
        ax.legend()
        report.figure(fig, fname, caption)

    def distribution_figure(quantity, unit, times_s, fname, caption, title):
        fig, axes = plt.subplots(1, len(times_s), figsize=(13, 4), constrained_layout=True)
        for ax, ts in zip(axes, times_s):
            j = int(round(ts / 0.1))
            js = int(round(ts))
            ax.bar(np.arange(1, n + 1), 1e3 * getattr(sol, quantity)[j], color=colours)
            if js < len(sim_t):                                   # (--quick: short runs)
                ax.plot(np.arange(1, n + 1), 1e3 * sim[quantity][js], 'k.', label='prototype')
            ax.set(xlabel='cylinder', ylabel=unit, title=f'{title}, t = {ts:g} s')
            lo = 1e3 * getattr(sol, quantity)[j].min()
            hi = 1e3 * getattr(sol, quantity)[j].max()
            pad = 0.3 * (hi - lo) + 1e-12
            ax.set_ylim(lo - pad, hi + pad)
            ax.set_xticks(np.arange(1, n + 1))
            ax.tick_params(axis='x', labelsize=7)
            ax.grid(True, alpha=0.3)
        axes[0].legend(handles=[plt.Rectangle((0, 0), 1, 1, color=c)
                                for c in list(group_colours.values())[:len(names)]],
                       labels=[f'group {g}' for g in names], fontsize=8)
        report.figure(fig, fname, caption)

    head('### Figs. 10 and 11: stroke velocities')
    head('')
    time_figure('velocities', 'stroke velocity (mm/s)', 'fig10_velocity_time.png',
                'Fig. 10 reproduced: velocities of cylinders 4, 11, 18, 25.',
                'Fig. 10: velocity against time')
    distribution_figure('velocities', 'velocity (mm/s)', (10.0, 30.0),
                        'fig11_velocity_distribution.png',
                        'Fig. 11 reproduced: velocities of all cylinders at 10 s and 30 s '
                        '(bars core, dots prototype; y axis zoomed).', 'Fig. 11')
    head('### Figs. 12 and 13: stroke accelerations (exact form)')
    head('')
    time_figure('accelerations', 'stroke acceleration (mm/s$^2$)',
                'fig12_acceleration_time.png',
                'Fig. 12 reproduced: accelerations of cylinders 4, 11, 18, 25.',
                'Fig. 12: acceleration against time')
    distribution_figure('accelerations', 'acceleration (mm/s$^2$)', (30.0, 50.0),
                        'fig13_acceleration_distribution.png',
                        'Fig. 13 reproduced: accelerations of all cylinders at 30 s and 50 s '
                        '(bars core, dots prototype; y axis zoomed).', 'Fig. 13')

    # ------------------------------------------------------------- findings
    head('## 3. The paper\'s qualitative findings')
    head('')
    head('Checked on the core solution with the assumed attitude (numbers computed by the '
         'script).')
    head('')
    v, a = sol.velocities, sol.accelerations
    j10, j30, j50 = (int(round(x / 0.1)) for x in (10, 30, 50))
    gi = g_index
    dist = _clock_distance_deg(clock, turn_deg)               # from the turn direction, deg

    def where(k):
        return f'No. {k} (clock {clock[k - 1]:.0f} deg, {dist[k - 1]:.0f} deg from the turn)'

    head(f'The shield axis turns toward clock angle {turn_deg:.1f} deg (measured from 12 '
         'o\'clock toward the left, as the cylinders\' clock angles); "from the turn" below is a '
         'cylinder\'s angular distance from that direction. Orderings and sign counts use the '
         f'samples where every compared value exceeds {100 * ACTIVE_FRACTION:g} % of the peak.')
    head('')
    head('| paper\'s statement | verdict | evidence |')
    head('|---|---|---|')
    fig11_ok = []
    if have_abcd:
        ab_small = (max(gm[-1, gi['A']], gm[-1, gi['B']])
                    < min(gm[-1, gi['C']], gm[-1, gi['D']]))
        worst_slope = max(abs(f[0] - f[3]) for f in fits.values())
        report.check('Fig. 7: group mean strokes linear in the advance', all(
            fits[g][2] < 1e-4 for g in names),
            'largest deviation from a straight line '
            f'{1e3 * max(f[2] for f in fits.values()):.4f} mm; fitted slopes within '
            f'{worst_slope:.1e} of the first-order prediction for an attitude proportional to '
            'the advance (the assumption)')
        report.check('Fig. 7: mean strokes of A and B smaller than C and D', bool(ab_small),
                     'at 50 s: ' + ', '.join(f'{g} {1e3 * gm[-1, gi[g]]:.1f}' for g in 'ABCD')
                     + ' mm')
        members = {g: np.asarray(machine.groups[g]) - 1 for g in 'ABCD'}
        closest = int(np.argmin(np.abs(final - reference)))
        below = [int(i) + 1 for g in 'AB' for i in members[g] if final[i] >= reference]
        above = [int(i) + 1 for g in 'CD' for i in members[g] if final[i] <= reference]
        side = abs(dist[closest] - 90.0) < 15.0
        report.check('Fig. 8: at 50 s every stroke of A and B below the advance, of C and D '
                     'above', not below and not above,
                     'exceptions: ' + (', '.join(f'No. {k}' for k in below + above) or 'none')
                     + f'; closest to the advance: {where(closest + 1)} at '
                     f'{1e3 * (final[closest] - reference):+.2f} mm'
                     + (', near 90 deg from the turn, where it leaves the stroke unchanged to '
                        'first order' if side else ''))
        report.check('Fig. 9: pitch proportional to A - C, yaw to B - D, slope set by the '
                     'structure', abs(fit_p[0] / pred_p - 1) < 0.01
                     and abs(fit_y[0] / pred_y - 1) < 0.01,
                     f'fitted {fit_p[0]:.5f} / {fit_y[0]:.5f} rad/m against the geometry\'s '
                     f'{pred_p:.5f} / {pred_y:.5f} rad/m')
        for ts, j in ((10, j10), (30, j30)):
            vg = sol.group_mean_velocities[j]
            fig11_ok.append(bool(max(vg[gi['A']], vg[gi['B']]) < min(vg[gi['C']], vg[gi['D']])))
    picks = [k - 1 for k in PICKS]

    def monotone_row(claim, values, sign, bend):
        # sign: required sign of d/dt; bend: required sign of d2/dt2 (both at every sample).
        d1 = np.diff(values[:, picks], axis=0)
        d2 = np.diff(d1, axis=0)
        ok1, ok2 = np.mean(sign * d1 > 0), np.mean(bend * d2 > 0)
        report.check(claim, bool(ok1 == 1.0 and ok2 == 1.0),
                     f'd/dt {"<" if sign < 0 else ">"} 0 at {100 * ok1:.1f} % and d2/dt2 '
                     f'{"<" if bend < 0 else ">"} 0 at {100 * ok2:.1f} % of the 0.1 s steps '
                     f'for No. {", ".join(map(str, PICKS))} (from finite differences of the '
                     'core solution)')

    def order_row(values, low, high, at_j, unit, scale, digits):
        verdict, what, count, reversed_all = ordering_verdict(values, PICKS, low, high)
        order = [PICKS[int(i)] for i in np.argsort(values[at_j, picks])]
        nearest = PICKS[int(np.argmin(dist[picks]))]
        farthest = PICKS[int(np.argmax(dist[picks]))]
        at = ', '.join(f'{scale * values[at_j, k]:.{digits}f}' for k in picks)
        evidence = (f'{count} samples: {what}; at {at_j * 0.1:g} s from smallest to largest '
                    f'No. {order} ({at} {unit} for {", ".join(map(str, PICKS))}). Of the '
                    f'four, {where(nearest)} is nearest the turn and {where(farthest)} '
                    'farthest')
        return verdict, evidence, reversed_all

    monotone_row('Fig. 10: velocities decrease with time, faster and faster', v, -1, -1)
    verdict, evidence, reversed_ = order_row(v, 18, 4, j10, 'mm/s', 1e3, 4)
    # The paper's claim is No. 4 maximal, No. 18 minimal: "low" = 18, "high" = 4.
    deflect_small = fig11_ok and all(fig11_ok)
    nearest = PICKS[int(np.argmin(dist[picks]))]
    if reversed_ and nearest == 4 and deflect_small:
        evidence += (f'; No. {nearest}, on the side the shield turns toward, extends least, as '
                     'the Fig. 11 rows below and the paper\'s own Fig. 11 text and Sec. 6 say '
                     '(smaller velocities in the deflection direction), so its Fig. 10 sentence '
                     'contradicts them')
    report.check('Fig. 10: "the velocity of No. 4 was maximal, No. 18 minimal"', verdict,
                 evidence)

    def equal_row(claim, values, unit, scale, digits):
        gap = float(np.max(np.abs(values[:, 10] - values[:, 24])))
        spread = float(np.max(np.abs(values[:, 3] - values[:, 17])))
        both = all(abs(dist[k - 1] - 90.0) < 15.0 for k in (11, 25))
        report.check(claim, gap < 0.1 * spread,
                     f'max |No. 11 - No. 25| = {scale * gap:.{digits}f} {unit} against a '
                     f'4-to-18 spread of {scale * spread:.{digits}f} {unit} '
                     f'({100 * gap / spread:.1f} %; bound 10 %)'
                     + (f'; both lie near 90 deg from the turn ({dist[10]:.0f} and '
                        f'{dist[24]:.0f} deg), where it changes the strokes least'
                        if both else ''))

    equal_row('Fig. 10: velocities of No. 11 and No. 25 basically equal', v, 'mm/s', 1e3, 4)
    if have_abcd:
        for (ts, j), ok in zip(((10, j10), (30, j30)), fig11_ok):
            vg = sol.group_mean_velocities[j]
            report.check(f'Fig. 11: at {ts} s velocities of A and B smaller than C and D',
                         ok, 'group means (core) ' + ', '.join(
                             f'{g} {1e3 * vg[gi[g]]:.4f}' for g in 'ABCD') + ' mm/s')
    monotone_row('Fig. 12: accelerations grow in the negative direction, more and more '
                  'slowly', a, -1, +1)
    verdict, evidence, _ = order_row(a, 4, 18, j30, 'mm/s^2', 1e3, 5)
    report.check('Fig. 12: "the acceleration of No. 4 was minimal, and the velocity [sic: '
                 'acceleration] of No. 18 maximal"', verdict, evidence)
    equal_row('Fig. 12: "the velocities [sic: accelerations] of No. 11 and No. 25 were '
              'basically equal"', a, 'mm/s^2', 1e3, 5)
    if have_abcd:
        for ts, j in ((30, j30), (50, j50)):
            ag = _member_means(sol, np.abs(a[j]))
            ok = max(ag[gi['A']], ag[gi['B']]) < min(ag[gi['C']], ag[gi['D']])
            report.check(f'Fig. 13: at {ts} s the accelerations are smallest (in magnitude) in '
                         'the deflection direction', bool(ok), 'group mean |a| ' + ', '.join(
                             f'{g} {1e3 * ag[gi[g]]:.5f}' for g in 'ABCD') + ' mm/s^2')
    worst_rel = max(worst.values())
    worst_q = max(worst, key=worst.get)
    report.check('Sec. 6: analytical model and virtual prototype agree within 0.1 %',
                 bool(worst_rel < PAPER_TOLERANCE),
                 f'largest relative difference here {worst_rel:.1e} ({worst_q}, Section 1), '
                 f'{PAPER_TOLERANCE / worst_rel:.0e} times below 0.1 %')
    report.check('Sec. 6: simulation "slightly larger" than theory in velocity and '
                 'acceleration', bias['verdict'], bias['evidence'])
    head('')
    head('Figure 6 (the target pose parameters against time) is not in the paper\'s text, so '
         'neither it nor anything that depends on the real attitude profile can be compared; '
         'the statements above are checked against the assumed profile.')
    head('')

    # ------------------------------------------------------------- paper acceleration form
    head('## 4. The paper\'s acceleration form (Eq. 32/34) against the exact form')
    head('')
    head('Eq. 34 differentiates the Jacobian as if the cylinder axes u_i rotated with the '
         'shield, which drops the cylinders\' own swing. The virtual prototype measures the '
         'exact form (its difference to each is shown):')
    head('')
    head('| run | max abs error of Eq. 32/34 | relative to peak | prototype vs exact | '
         'prototype vs Eq. 32/34 |')
    head('|---|---|---|---|---|')
    form_rel, separation = {}, {}
    for name, c in comparisons.items():
        tr = runs[name][0](c.times)
        paper_acc = paper_stroke_accelerations(
            machine, tr.positions, tr.rotations, velocity=tr.velocities,
            angular_velocity=tr.angular_velocities, acceleration=tr.accelerations,
            angular_acceleration=tr.angular_accelerations)
        exact = c.core['accelerations']
        err = np.abs(paper_acc - exact)
        peak = np.abs(exact).max()
        form_rel[name] = err.max() / peak
        vp_paper = np.abs(c.sim['accelerations'] - paper_acc).max()
        separation[name] = (err.max() / c.differences['accelerations'].max_abs,
                            vp_paper > c.differences['accelerations'].max_abs)
        head(f'| {name} | {err.max():.2e} m/s^2 | {form_rel[name]:.1e} | '
             f'{c.differences["accelerations"].max_abs:.1e} m/s^2 | {vp_paper:.1e} m/s^2 |')
    head('')
    above = [name for name, r in form_rel.items() if r > PAPER_TOLERANCE]
    factor = min(r for r, _ in separation.values())
    sides = all(closer for _, closer in separation.values())
    head(f'On {"both runs" if len(separation) == 2 else "every run"} the error of the paper\'s '
         f'form is at least {factor:.0f} times the prototype\'s disagreement with the exact '
         'form: ' + ('the simulator tells the two apart and sides with the exact form. '
                     if factor > 10 and sides else
                     'the simulator does not clearly separate the two forms. ')
         + ''.join(f'On the {name} run the paper\'s form is off by {form_rel[name]:.1e} of the '
                   f'peak acceleration, {form_rel[name] / PAPER_TOLERANCE:.0f} times the 0.1 % '
                   'agreement the paper reports. ' for name in above)
         + (f'On the Eq. 37 run (with the assumed attitude) it stays below 0.1 % of the peak '
            f'({form_rel["paper"]:.1e}): the cylinders barely swing there, which may be why the '
            'paper\'s ADAMS comparison did not reveal it. ' if form_rel['paper'] <= 1e-3
            else '')
         + 'The absolute errors are small because shield accelerations are tiny.')
    head('')

    # ------------------------------------------------------------- workspace
    head('## 5. Workspace: reachable pitch and yaw (the paper\'s open question)')
    head('')
    head('`shield_ik_core.workspace` (CLI: `shield-ik workspace --advance M`) bisects, per '
         'direction in the pitch-yaw plane, the largest attitude that keeps every limit, with '
         'zero roll, the shield origin on the ring axis and the axial position chosen so that '
         'the mean stroke equals the advance.')
    head('')
    head('| machine | advance (m) | pitch down | pitch up | yaw left | yaw right | limits |')
    head('|---|---|---|---|---|---|---|')
    parameters = load_parameters(default_config_path())
    parameters['limits.max_sway_angle_deg'] = 0.0
    no_sway = machine_from_parameters(parameters)
    envelopes = {'default': [], 'no sway limit': []}
    for label, m_ in (('default', machine), ('no sway limit', no_sway)):
        for adv in (0.3, 1.075, 2.0):
            env = workspace_envelope(m_, adv, directions=72)
            envelopes[label].append(env)
            ext = env.extremes
            limits = sorted(set(env.limits))
            head(f'| {label} | {adv:g} | ' + ' | '.join(
                f'{math.degrees(ext[k][0]):.3f} deg' for k in
                ('pitch_down', 'pitch_up', 'yaw_left', 'yaw_right')) + f' | {", ".join(limits)} |')
    head('')
    for label, envs in envelopes.items():
        fname = 'workspace_' + label.replace(' ', '_') + '.png'
        path = report.figures / fname
        plot_envelope(envs, path, title=f'Reachable attitude, {label} machine')
        report.written.append(path)
        head(f'![workspace {label}](figures/{fname})')
        head('')
    head(_workspace_text(machine, radius, envelopes))
    head('')
    elapsed = time.perf_counter() - started
    head(f'*Generated in {elapsed:.0f} s.*')
    path = report.docs / 'validation.md'
    path.write_text('\n'.join(report.lines) + '\n')
    print(headline)
    print(f'wrote {path} and {len(report.written)} figures in {elapsed:.0f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
