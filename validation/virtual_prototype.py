"""MuJoCo virtual prototype of the thrust mechanism, the counterpart of the paper's ADAMS model.

The model is generated from a core :class:`~shield_ik_core.Machine` (no hand-copied numbers):

* the segment ring is the world body; each ring point A_i is the centre of a ball joint;
* per cylinder, a *sleeve* body hangs on that ball joint and a *rod* body slides in the sleeve
  along its axis (a slide joint); the rod's tip site is closed onto the shield's site B_i by a
  ``connect`` equality constraint (site semantics: the two points coincide) -- the paper's
  "one sliding pair and two spherical pairs" per branch (Sec. 4.2 (c)), since a point closure
  leaves the rotation at B_i free;
* the shield is a free body driven along the target trajectory ("general point motion",
  Sec. 4.2 (d)): before every step its position, attitude and twist are set to the target's, and
  a feed-forward force and torque, evaluated at the time of every RK4 stage (a control
  callback), give it the target's acceleration within the step. Its mass is large compared with
  the cylinders' so that their reaction does not disturb it. Gravity and contacts are off.

The cylinders move by MuJoCo's own constrained forward dynamics and integration (RK4 by
default), held on the closure by the equality constraints (stiff solref, solimp 0.9999, Newton
solver). Nothing of the core's kinematics is used: what is measured is the simulator's own joint
state, read from ``qpos``, ``qvel`` and ``qacc`` of each slide joint, with ``qacc`` from a
``mj_forward`` at the recorded state (after an RK4 ``mj_step`` it would hold the stages' weighted
mean instead). The rod's tip sits at the closed length L_i from A_i when the slide is at 0, so the
slide position *is* the stroke l_i = |B_i - A_i| - L_i, with no offset.

Why the choices: semi-implicit Euler lags the velocities by half a step against the positions
(an error of a dt / 2 in ``qvel``); a feed-forward held constant over an RK4 step leaves the
cylinders' velocities O(jerk dt^2) off the closure, which the constraint damping 2 / timeconst
multiplies into ``qacc``. What remains is the constraint softness: MuJoCo realises the fraction
solimp (at most 0.9999) of the reference constraint acceleration.

Only the initial state is assembled explicitly (as ADAMS' initial-conditions analysis does): the
ball joints are turned so that every rod points from A_i to B_i at the start pose, the slides set
to that distance minus L_i, and the cylinders' joint velocities are the least-squares solution of
MuJoCo's own constraint Jacobian with the shield's start twist. All geometry for this comes from
MuJoCo's kinematics (site positions), not from the core.

Run as a script for the full comparison on both reference trajectories.
"""

import dataclasses
from dataclasses import dataclass
import functools
import math
import time

import numpy as np

from shield_ik_core import paper_trajectory, steering_manoeuvre

try:
    import mujoco
except ImportError:  # pragma: no cover - the test skips with this reason
    mujoco = None

__all__ = ['Comparison', 'Difference', 'ModelSettings', 'VirtualPrototype', 'build_mjcf',
           'format_table', 'reference_trajectories', 'run_comparison']

#: Shield mass and rotational inertia: large against the cylinders so their reaction is nil.
SHIELD_MASS_KG = 1.0e6
SHIELD_INERTIA_KG_M2 = 1.0e7
#: Cylinder sleeve and rod masses (light; they only need to be consistent and non-zero).
SLEEVE_MASS_KG = 1.0
ROD_MASS_KG = 1.0


@dataclass(frozen=True)
class ModelSettings:
    """Numerical settings of the virtual prototype.

    Attributes
    ----------
    timestep_s : float
        Integration step (s).
    timeconst_s : float or None
        Time constant of the equality constraints' stabilisation (solref, s); None means ten
        time steps. MuJoCo clamps it to at least two steps. Shorter corrects drift faster but
        multiplies small velocity residuals into the accelerations (damping 2 / timeconst).
    dampratio : float
        solref damping ratio (1 = critical).
    impedance : float
        solimp d0 = dwidth: the fraction of the reference constraint acceleration the solver
        realises; MuJoCo's maximum is 0.9999. The residual 1 - d is the constraint softness
        that sets the remaining differences.
    iterations, tolerance : int, float
        Newton solver iteration limit and tolerance.
    integrator : str
        'RK4' (default) or 'Euler' (semi-implicit: velocities lag the positions by half a step,
        which shows as a velocity error of a dt / 2).
    """

    timestep_s: float = 1.0e-3
    timeconst_s: float = None
    dampratio: float = 1.0
    impedance: float = 0.9999
    iterations: int = 100
    tolerance: float = 1.0e-14
    integrator: str = 'RK4'

    @property
    def solref_timeconst_s(self):
        """The time constant actually written into the model (s)."""
        return self.timeconst_s or 10.0 * self.timestep_s


def _fmt(values):
    return ' '.join(f'{float(v):.17g}' for v in np.ravel(values))


def build_mjcf(machine, settings=ModelSettings(), start_position=None):
    """MJCF text of the virtual prototype of ``machine`` (all lengths in m, masses in kg)."""
    n = machine.cylinder_count
    timeconst = settings.solref_timeconst_s
    start = machine.retracted_position() if start_position is None else start_position
    # Length scale for visual geoms and inertias only.
    radius = float(np.mean(np.linalg.norm(machine.ring_points[:, 1:], axis=1))) or 1.0
    width = len(machine.cylinder_names[0]) - len('cylinder_')
    lines = [
        '<mujoco model="shield_thrust_mechanism">',
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option timestep="{settings.timestep_s:.17g}" integrator="{settings.integrator}" '
        f'iterations="{settings.iterations}" tolerance="{settings.tolerance:.3g}" '
        'ls_iterations="50" solver="Newton" jacobian="dense" gravity="0 0 0">',
        '    <flag contact="disable" gravity="disable" warmstart="enable"/>',
        '  </option>',
        '  <default>',
        f'    <equality solref="{timeconst:.17g} {settings.dampratio:.17g}" '
        f'solimp="{settings.impedance:.17g} {settings.impedance:.17g} 0.001 0.5 2"/>',
        '    <geom contype="0" conaffinity="0" group="1"/>',
        '  </default>',
        '  <worldbody>',
        f'    <geom name="ring" type="cylinder" size="{1.1 * radius:.6g} 0.05" '
        f'pos="-0.05 0 0" zaxis="1 0 0" rgba="0.6 0.6 0.6 0.3"/>',
        f'    <body name="shield" pos="{_fmt(start)}">',
        '      <freejoint name="shield"/>',
        f'      <inertial pos="0 0 0" mass="{SHIELD_MASS_KG:.17g}" '
        f'diaginertia="{_fmt([SHIELD_INERTIA_KG_M2] * 3)}"/>',
        f'      <geom type="cylinder" size="{1.1 * radius:.6g} 0.05" pos="0.05 0 0" '
        'zaxis="1 0 0" rgba="0.2 0.4 0.8 0.3"/>',
    ]
    for i in range(n):
        lines.append(f'      <site name="shield_point_{i + 1:0{width}d}" '
                     f'pos="{_fmt(machine.shield_points[i])}" size="0.03"/>')
    lines.append('    </body>')
    for i in range(n):
        k = f'{i + 1:0{width}d}'
        closed = float(machine.closed_lengths[i])
        # Sleeve frame: z along the ring axis; the ball joint turns it onto the cylinder's axis.
        lines += [
            f'    <body name="sleeve_{k}" pos="{_fmt(machine.ring_points[i])}" zaxis="1 0 0">',
            f'      <joint name="ball_{k}" type="ball"/>',
            f'      <inertial pos="0 0 {0.25 * closed:.17g}" mass="{SLEEVE_MASS_KG}" '
            f'diaginertia="{_fmt([0.1, 0.1, 0.01])}"/>',
            f'      <geom type="capsule" fromto="0 0 0 0 0 {0.5 * closed:.17g}" size="0.11" '
            'rgba="0.8 0.3 0.2 1"/>',
            f'      <body name="rod_{k}">',
            f'        <joint name="slide_{k}" type="slide" axis="0 0 1"/>',
            f'        <inertial pos="0 0 {0.75 * closed:.17g}" mass="{ROD_MASS_KG}" '
            f'diaginertia="{_fmt([0.1, 0.1, 0.01])}"/>',
            f'        <geom type="capsule" fromto="0 0 {0.5 * closed:.17g} 0 0 {closed:.17g}" '
            'size="0.09" rgba="0.8 0.8 0.8 1"/>',
            f'        <site name="rod_tip_{k}" pos="0 0 {closed:.17g}" size="0.03"/>',
            '      </body>',
            '    </body>',
        ]
    lines += ['  </worldbody>', '  <equality>']
    for i in range(n):
        k = f'{i + 1:0{width}d}'
        lines.append(f'    <connect name="closure_{k}" site1="rod_tip_{k}" '
                     f'site2="shield_point_{k}"/>')
    lines += ['  </equality>', '</mujoco>']
    return '\n'.join(lines) + '\n'


def _quat_wxyz_from_matrix(rotation):
    """MuJoCo quaternion (w, x, y, z) of a rotation matrix."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rotation, float).ravel())
    return q


def _align_z(direction):
    """Quaternion (w, x, y, z) of the smallest rotation taking +z onto the unit ``direction``."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, direction)
    s = np.linalg.norm(axis)
    c = float(np.dot(z, direction))
    if s < 1e-15:
        return np.array([1.0, 0.0, 0.0, 0.0]) if c > 0 else np.array([0.0, 1.0, 0.0, 0.0])
    angle = math.atan2(s, c)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis / s])


class VirtualPrototype:
    """A compiled MuJoCo model of ``machine`` and the stepping that drives its shield."""

    def __init__(self, machine, settings=ModelSettings(), start_position=None):
        if mujoco is None:
            raise RuntimeError('the virtual prototype needs the mujoco package '
                               '(pip install -r requirements/dev.txt)')
        self.machine = machine
        self.settings = settings
        self.xml = build_mjcf(machine, settings, start_position)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        n = machine.cylinder_count
        names = [name[len('cylinder_'):] for name in machine.cylinder_names]
        joint = {kind: [m.joint(f'{kind}_{k}') for k in names] for kind in ('ball', 'slide')}
        self._slide_qpos = np.array([j.qposadr[0] for j in joint['slide']])
        self._slide_dof = np.array([j.dofadr[0] for j in joint['slide']])
        self._ball_qpos = np.array([j.qposadr[0] for j in joint['ball']])
        self._ball_dof = np.array([j.dofadr[0] for j in joint['ball']])
        shield = m.joint('shield')
        self._shield_qpos = int(shield.qposadr[0])
        self._shield_dof = int(shield.dofadr[0])
        self._shield_body = m.body('shield').id
        self._sleeve_body = np.array([m.body(f'sleeve_{k}').id for k in names])
        self._shield_site = np.array([m.site(f'shield_point_{k}').id for k in names])
        self._tip_site = np.array([m.site(f'rod_tip_{k}').id for k in names])
        self._n = n

    # ------------------------------------------------------------------ driving the shield
    def set_shield(self, position, rotation, velocity, angular_velocity):
        """Put the shield on the target: pose and twist in the ring frame {A} (= MuJoCo world)."""
        d = self.data
        a = self._shield_qpos
        d.qpos[a:a + 3] = position
        d.qpos[a + 3:a + 7] = _quat_wxyz_from_matrix(rotation)
        b = self._shield_dof
        d.qvel[b:b + 3] = velocity
        # MuJoCo's free joint takes the angular velocity in the body frame.
        d.qvel[b + 3:b + 6] = np.asarray(rotation).T @ angular_velocity

    def push_shield(self, acceleration, angular_acceleration):
        """Feed-forward force and torque that give the shield the target's acceleration."""
        # Centre of mass at the shield origin and isotropic inertia: omega x I omega = 0.
        self.data.xfrc_applied[self._shield_body, :3] = SHIELD_MASS_KG * np.asarray(acceleration)
        self.data.xfrc_applied[self._shield_body, 3:] = (SHIELD_INERTIA_KG_M2
                                                         * np.asarray(angular_acceleration))

    def assemble(self, position, rotation, velocity, angular_velocity):
        """Initial conditions consistent with the closure, from MuJoCo's own kinematics."""
        m, d = self.model, self.data
        self.set_shield(position, rotation, velocity, angular_velocity)
        d.qpos[self._slide_qpos] = 0.0
        for adr in self._ball_qpos:
            d.qpos[adr:adr + 4] = (1.0, 0.0, 0.0, 0.0)
        mujoco.mj_kinematics(m, d)
        for i in range(self._n):
            a_world = d.xpos[self._sleeve_body[i]]
            b_world = d.site_xpos[self._shield_site[i]]
            gap = b_world - a_world
            distance = np.linalg.norm(gap)
            frame = d.xmat[self._sleeve_body[i]].reshape(3, 3)  # sleeve frame at zero ball angle
            adr = self._ball_qpos[i]
            d.qpos[adr:adr + 4] = _align_z(frame.T @ gap / distance)
            d.qpos[self._slide_qpos[i]] = distance - self.machine.closed_lengths[i]
        # Velocities: J_cyl qvel_cyl = -J_shield qvel_shield (min-norm; the spin of each
        # cylinder about its own axis is unconstrained and stays zero).
        mujoco.mj_forward(m, d)
        jac = d.efc_J.reshape(-1, m.nv)[:d.nefc]
        s = slice(self._shield_dof, self._shield_dof + 6)
        cyl = np.ones(m.nv, bool)
        cyl[s] = False
        qvel_cyl, *_ = np.linalg.lstsq(jac[:, cyl], -jac[:, s] @ d.qvel[s], rcond=None)
        d.qvel[cyl] = qvel_cyl
        mujoco.mj_forward(m, d)

    def closure_error(self):
        """Largest distance between a rod tip and its shield point (m), current state."""
        d = self.data
        return float(np.max(np.linalg.norm(d.site_xpos[self._tip_site]
                                            - d.site_xpos[self._shield_site], axis=1)))

    def run(self, trajectory, duration_s, start_s=0.0, record_every=1):
        """Drive the shield along ``trajectory`` from ``start_s`` for ``duration_s`` and measure.

        Parameters
        ----------
        trajectory : callable
            ``trajectory(times) -> Trajectory`` (e.g. a bound :func:`paper_trajectory`); it is
            sampled every half time step, the instants at which RK4 evaluates the dynamics.
        duration_s, start_s : float
            Simulated interval (s).
        record_every : int
            Record every k-th time step.

        Returns
        -------
        times : ndarray, shape (K,)
        strokes, velocities, accelerations : ndarray, shape (K, n)
            The slide joints' qpos (m), qvel (m/s) and qacc (m/s^2).
        closure_error_m : float
            Largest distance between a rod tip and its shield point at the recorded states.

        The shield's own pose at the recorded states (MuJoCo's body position and orientation
        in the world = ring frame) is kept in ``self.shield_positions`` (K, 3) and
        ``self.shield_rotations`` (K, 3, 3).
        """
        m, d = self.model, self.data
        dt = m.opt.timestep
        steps = int(round(duration_s / dt))
        half = start_s + 0.5 * dt * np.arange(2 * steps + 1)
        tr = trajectory(half)
        self.assemble(tr.positions[0], tr.rotations[0], tr.velocities[0],
                      tr.angular_velocities[0])
        d.time = start_s

        def on_control(model, data):
            # Called by every evaluation of the dynamics (each RK4 stage), at its own time:
            # the feed-forward follows the target's acceleration within the step.
            j = min(max(int(round((data.time - start_s) / (0.5 * dt))), 0), len(half) - 1)
            self.push_shield(tr.accelerations[j], tr.angular_accelerations[j])

        keep = np.arange(0, steps + 1, record_every)
        out = np.empty((3, len(keep), self._n))
        self.shield_positions = np.empty((len(keep), 3))
        self.shield_rotations = np.empty((len(keep), 3, 3))
        closure = 0.0
        k = 0
        previous = mujoco.get_mjcb_control()
        mujoco.set_mjcb_control(on_control)
        try:
            for j in range(steps + 1):
                # The target pose and twist at this instant (general point motion).
                self.set_shield(tr.positions[2 * j], tr.rotations[2 * j], tr.velocities[2 * j],
                                tr.angular_velocities[2 * j])
                d.time = half[2 * j]
                if j % record_every == 0:
                    # Forward dynamics at this state: qacc is the simulator's acceleration
                    # here (after an RK4 mj_step, qacc holds the stages' weighted mean).
                    mujoco.mj_forward(m, d)
                    out[0, k] = d.qpos[self._slide_qpos]
                    out[1, k] = d.qvel[self._slide_dof]
                    out[2, k] = d.qacc[self._slide_dof]
                    self.shield_positions[k] = d.xpos[self._shield_body]
                    self.shield_rotations[k] = d.xmat[self._shield_body].reshape(3, 3)
                    closure = max(closure, self.closure_error())
                    k += 1
                if j < steps:
                    mujoco.mj_step(m, d)
        finally:
            mujoco.set_mjcb_control(previous)
        return half[2 * keep], out[0], out[1], out[2], closure


# ---------------------------------------------------------------------- comparison with the core
#: The reference runs: trajectory function and the interval the paper / the core document.
REFERENCE_RUNS = {
    'paper': (paper_trajectory, 50.0),
    'steering': (steering_manoeuvre, 60.0),
}

QUANTITIES = ('strokes', 'velocities', 'accelerations')
UNITS = {'strokes': 'm', 'velocities': 'm/s', 'accelerations': 'm/s^2'}
LABELS = {'strokes': 'stroke', 'velocities': 'velocity', 'accelerations': 'acceleration (qacc)',
          'fd_accelerations': 'acceleration (FD of sim qvel)'}


def reference_trajectories(machine):
    """``{name: (trajectory(times), duration_s)}`` of the reference runs from the machine's
    retracted start pose."""
    start = machine.retracted_position()
    return {name: (functools.partial(fn, start_position=start), duration)
            for name, (fn, duration) in REFERENCE_RUNS.items()}


@dataclass(frozen=True)
class Difference:
    """Simulator minus core for one quantity.

    ``relative`` values divide by the core's peak magnitude of the same cylinder over the run
    (strokes, velocities and accelerations all cross or start at zero, so a pointwise ratio
    would be meaningless there).

    Attributes
    ----------
    max_abs, max_rel : float
        Over all cylinders and samples (unit of the quantity; dimensionless).
    per_cylinder_abs, per_cylinder_rel : ndarray, shape (n,)
        Over time, per cylinder.
    over_time_abs : ndarray, shape (K,)
        Over cylinders, per sample.
    mean_signed : float
        Mean of sim - core over everything (a bias would show here).
    worst_cylinder : int
        1-based cylinder of ``max_rel``.
    worst_time_s : float
        Time of ``max_abs``.
    """

    max_abs: float
    max_rel: float
    per_cylinder_abs: np.ndarray
    per_cylinder_rel: np.ndarray
    over_time_abs: np.ndarray
    mean_signed: float
    worst_cylinder: int
    worst_time_s: float


def _difference(times, sim, core):
    diff = sim - core
    absdiff = np.abs(diff)
    peak = np.max(np.abs(core), axis=0)
    per_abs = absdiff.max(axis=0)
    per_rel = per_abs / np.where(peak > 0, peak, np.inf)
    k = np.unravel_index(np.argmax(absdiff), absdiff.shape)[0]
    return Difference(float(per_abs.max()), float(per_rel.max()), per_abs, per_rel,
                      absdiff.max(axis=1), float(diff.mean()), int(np.argmax(per_rel)) + 1,
                      float(times[k]))


@dataclass(frozen=True)
class Comparison:
    """Virtual prototype against ``shield_ik_core.solve`` along one trajectory.

    Attributes
    ----------
    times : ndarray, shape (K,)
    sim, core : dict of str to ndarray, shape (K, n)
        'strokes' (m), 'velocities' (m/s), 'accelerations' (m/s^2); ``sim`` also holds
        'fd_accelerations', central differences of the simulator's own qvel (one-sided at the
        ends), as a cross-check of qacc.
    differences : dict of str to Difference
        For 'strokes', 'velocities', 'accelerations' and 'fd_accelerations' (against the core's
        accelerations).
    closure_error_m : float
        Largest rod-tip to shield-point distance at the recorded states.
    settings : ModelSettings
    wall_time_s : float
    """

    times: np.ndarray
    sim: dict
    core: dict
    differences: dict
    closure_error_m: float
    settings: ModelSettings
    wall_time_s: float

    def summary(self):
        """Flat dict of the headline numbers (JSON-ready)."""
        out = {'closure_error_m': self.closure_error_m, 'timestep_s': self.settings.timestep_s,
               'integrator': self.settings.integrator, 'samples': int(len(self.times)),
               'wall_time_s': self.wall_time_s}
        for name, diff in self.differences.items():
            out[f'{name}_max_abs'] = diff.max_abs
            out[f'{name}_max_rel'] = diff.max_rel
            out[f'{name}_worst_cylinder'] = diff.worst_cylinder
        return out


def run_comparison(machine, trajectory='paper', dt=1.0e-3, duration_s=None, *, start_s=0.0,
                   record_every=1, settings=None, sim_machine=None):
    """Simulate ``trajectory`` on the virtual prototype and compare with the core.

    Parameters
    ----------
    machine : Machine
        The machine the core solves (and, unless ``sim_machine`` is given, the one simulated).
    trajectory : {'paper', 'steering'} or callable
        A reference run from the machine's retracted pose, or ``trajectory(times) ->
        Trajectory``.
    dt : float
        Simulation time step (s).
    duration_s : float, optional
        Simulated interval; default the reference run's (50 s, 60 s).
    record_every : int
        Keep every k-th step.
    settings : ModelSettings, optional
        Overrides; its time step is replaced by ``dt``.
    sim_machine : Machine, optional
        Simulate this machine instead (to show that a wrong model disagrees).

    Returns
    -------
    Comparison
    """
    if isinstance(trajectory, str):
        try:
            trajectory, default_duration = reference_trajectories(machine)[trajectory]
        except KeyError:
            raise ValueError(f'trajectory must be one of {sorted(REFERENCE_RUNS)} or a callable, '
                             f'got {trajectory!r}') from None
        duration_s = default_duration if duration_s is None else duration_s
    elif duration_s is None:
        raise ValueError('duration_s is needed for a trajectory given as a callable')
    settings = dataclasses.replace(settings or ModelSettings(), timestep_s=dt)
    prototype = VirtualPrototype(sim_machine or machine, settings)
    started = time.perf_counter()
    times, q, v, a, closure = prototype.run(trajectory, duration_s, start_s, record_every)
    wall = time.perf_counter() - started
    solution = trajectory(times).solve(machine)
    sim = {'strokes': q, 'velocities': v, 'accelerations': a,
           'fd_accelerations': np.gradient(v, times, axis=0, edge_order=2)}
    core = {'strokes': solution.strokes, 'velocities': solution.velocities,
            'accelerations': solution.accelerations}
    differences = {name: _difference(times, sim[name], core[name]) for name in QUANTITIES}
    differences['fd_accelerations'] = _difference(times, sim['fd_accelerations'],
                                                  core['accelerations'])
    return Comparison(times, sim, core, differences, closure, settings, wall)


def format_table(comparisons):
    """Markdown table of ``{run name: Comparison}``."""
    rows = ['| run | quantity | max abs diff | max rel diff (of peak) | worst cylinder | '
            'mean signed diff |', '|---|---|---|---|---|---|']
    for run, comparison in comparisons.items():
        for name in QUANTITIES + ('fd_accelerations',):
            diff = comparison.differences[name]
            unit = UNITS.get(name, 'm/s^2')
            label = LABELS[name]
            rows.append(f'| {run} | {label} | {diff.max_abs:.2e} {unit} | {diff.max_rel:.2e} | '
                        f'{diff.worst_cylinder} | {diff.mean_signed:+.1e} {unit} |')
    return '\n'.join(rows)


def main(argv=None):
    """Full comparison on both reference runs; prints the agreement table."""
    import argparse
    import json
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--dt', type=float, default=1.0e-3, help='time step (s)')
    parser.add_argument('--duration', type=float, default=None, help='override duration (s)')
    parser.add_argument('--json', help='write the summaries to this file')
    args = parser.parse_args(argv)
    from shield_ik_core import default_machine
    machine = default_machine()
    comparisons = {name: run_comparison(machine, name, args.dt, args.duration)
                   for name in REFERENCE_RUNS}
    print(format_table(comparisons))
    for name, comparison in comparisons.items():
        print(f'{name}: closure error {comparison.closure_error_m:.2e} m, '
              f'{len(comparison.times)} samples, {comparison.wall_time_s:.1f} s wall')
    if args.json:
        with open(args.json, 'w') as stream:
            json.dump({k: c.summary() for k, c in comparisons.items()}, stream, indent=2)


if __name__ == '__main__':
    main()
