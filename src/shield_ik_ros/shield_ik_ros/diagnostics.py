"""What the node's /diagnostics reports say: level, message and key values. No rclpy.

:class:`DiagnosticsReporter` builds the five reports (inputs, feasibility, timing, stroke
sensors, ring build) from the objects that own the facts; the node only turns each :class:`Report` into a
DiagnosticStatus.
"""

from dataclasses import dataclass
import enum

import numpy as np

from .setpoints import TickState

__all__ = ['DiagnosticsReporter', 'Level', 'Report']


class Level(enum.IntEnum):
    """diagnostic_msgs/DiagnosticStatus levels (same numbers)."""

    OK = 0
    WARN = 1
    ERROR = 2


@dataclass(frozen=True)
class Report:
    """One status: its part (inputs, feasibility, timing, stroke sensors), level, message, keys."""

    part: str
    level: Level
    message: str
    values: tuple


class DiagnosticsReporter:
    """Builds the reports; remembers what the previous inputs report already counted."""

    def __init__(self):
        self._rejected_reported = 0

    def inputs(self, inputs, state, now_ns):
        """The 'inputs' report of a :class:`~shield_ik_ros.inputs.GuidanceInputs`."""
        s = inputs.settings

        def age(rx_ns):
            return 'never' if rx_ns is None else f'{(now_ns - rx_ns) * 1e-9:.3f}'

        pose = inputs.pose
        pose_age = 'never' if pose is None else f'{(now_ns - pose.stamp_ns) * 1e-9:.3f}'
        rejected = inputs.rejected_total
        last = inputs.last_rejection
        values = [('target_pose stamp age s', pose_age),
                  ('target_pose receive age s', age(pose and pose.receive_ns)),
                  ('target_twist age s', age(inputs.twist_receive_ns)),
                  ('target_accel age s', age(inputs.accel_receive_ns)),
                  ('twist source',
                   'derived from poses' if s.derive_twist_from_poses else 'target_twist'),
                  ('twist frame', s.twist_frame)]
        values += [(f'received {topic}', count) for topic, count in inputs.received.items()]
        values += [('rejected total', rejected)]
        values += [(f'rejected {reason}', count) for reason, count in inputs.rejected.items()]
        values += [('last rejected', str(last) if last else 'none')]
        stale_streams = [topic for topic, held, rx_ns in (
            ('target_twist', inputs.twist,
             None if s.derive_twist_from_poses else inputs.twist_receive_ns),
            ('target_accel', inputs.accel, inputs.accel_receive_ns))
            if held is None and rx_ns is not None]
        if pose is None:
            level, message = Level.WARN, 'no valid target_pose yet'
        elif state is TickState.HOLD_STALE:
            level, message = Level.ERROR, (
                f'guidance stale: target_pose {pose_age} s old > input_timeout_s '
                f'{s.input_timeout_s:g}')
        elif rejected > self._rejected_reported:
            level, message = Level.WARN, (
                f'{rejected - self._rejected_reported} inputs rejected since the last report; '
                f'last: {last}')
        elif stale_streams:
            level, message = Level.WARN, (
                ' and '.join(stale_streams) + ' stale (older than input_timeout_s '
                f'{s.input_timeout_s:g}): using zero')
        else:
            level, message = Level.OK, 'inputs fresh'
        self._rejected_reported = rejected
        return Report('inputs', level, message, _strings(values))

    @staticmethod
    def feasibility(decider, following=None, lifecycle='active'):
        """The 'feasibility' report of a :class:`~shield_ik_ros.setpoints.SetpointDecider`.

        ``following`` is the node's :class:`~shield_ik_ros.feedback.FollowingError` (or None),
        ``lifecycle`` the node's lifecycle state ('active', 'deactivating', 'inactive', ...).
        """
        state = decider.state
        policy = decider.settings.unreachable_policy
        values = [('lifecycle', lifecycle), ('state', state.text),
                  ('unreachable_policy', policy)]
        sample = decider.sample
        if sample is not None:
            values.append(('stream', sample.mode.value))
            if sample.remaining_s:
                values.append(('stream time to go s', f'{sample.remaining_s:.3f}'))
        if decider.held is not None:
            values.append(('held strokes m' if state.is_hold else 'strokes m',
                           ' '.join(f'{x:.4f}' for x in decider.held)))
        if following is not None and following.largest is not None:
            values.append(('following error max m', f'{following.largest:.6f}'))
            values.append(('following error m', ' '.join(f'{x:.5f}' for x in following.errors)))
            if following.warning:
                values.append(('following error beyond warn', following.warning))
        infeasible = decider.infeasible
        if state in (TickState.HOLD_UNREACHABLE, TickState.HOLD_GUARD, TickState.SCALED) \
                and infeasible is not None:
            violations = infeasible.violations
            values.append(('violations', decider.violation_text(limit=len(violations))))
            values.append(('cylinders at fault', ' '.join(
                sorted({f'{v.cylinder}' for v in violations if v.cylinder is not None},
                       key=int)) or 'mechanism'))
            values.append(('limits at fault', ' '.join(sorted({v.limit for v in violations}))))
        if state is TickState.HOLD_GUARD and infeasible is None:
            values.append(('output guard', decider.guard_reason))
        if state is TickState.HOLD_FAULT:
            values.append(('internal error', decider.fault))
        if state in (TickState.HOLD_FOLLOWING, TickState.HOLD_FEEDBACK):
            values.append(('stop reason', decider.stop_reason))
        if state is TickState.SCALED:
            values.append(('scale factor', f'{decider.scale:.6g}'))
        if lifecycle not in ('active', 'deactivating'):
            level, message = Level.OK, f'{lifecycle} (lifecycle): publishing no setpoints'
        elif state.is_hold:
            text = decider.violation_text(limit=4)
            level, message = Level.ERROR, state.text + (': ' + text if text else '')
        elif state is TickState.SCALED:
            level, message = Level.WARN, (state.text + f' by {decider.scale:.4g}: '
                                          + decider.violation_text(limit=4))
        elif state in (TickState.WAITING, TickState.WAITING_FEEDBACK):
            level, message = Level.WARN, state.text
        elif state in (TickState.INACTIVE, TickState.RING_BUILD):
            level, message = Level.OK, state.text
        elif following is not None and following.warning:
            level, message = Level.WARN, f'following error beyond warn: {following.warning}'
        elif state is TickState.TRANSITION:
            go = sample.remaining_s if sample is not None else 0.0
            level, message = Level.OK, f'{state.text} ({go:.2f} s to go)'
        else:
            level, message = Level.OK, 'all limits hold'
        return Report('feasibility', level, message, _strings(values))

    @staticmethod
    def sensors(feedback, estimate, settings, now_ns):
        """The 'stroke sensors' report: the measured strokes and the pose estimated from them.

        ``feedback`` is a :class:`~shield_ik_ros.feedback.StrokeFeedback`, ``estimate`` a
        :class:`~shield_ik_ros.feedback.PoseFromStrokes` (or None when estimation is off).
        """
        age = feedback.age_s(now_ns)
        values = [('joint_states age s', 'never' if age is None else f'{age:.3f}'),
                  ('received joint_states', feedback.received),
                  ('rejected total', feedback.rejected_total)]
        values += [(f'rejected {reason}', count) for reason, count in feedback.rejected.items()]
        values += [('last rejected', feedback.last_rejection or 'none')]
        result = estimate.result if estimate is not None else None
        fault = result.fault if result is not None else None
        if result is not None:
            p, q = result.position, result.quaternion
            values += [('estimated position m', ' '.join(f'{x:.5f}' for x in p)),
                       ('estimated quaternion xyzw', ' '.join(f'{x:.6f}' for x in q)),
                       ('estimated dofs', ' '.join(result.estimated_dofs)),
                       ('test statistic', f'{result.statistic:.3g}'),
                       ('test threshold', f'{result.threshold:.3g}'),
                       ('largest residual m', f'{np.nanmax(np.abs(result.residuals)):.3g}')]
        if estimate is not None and estimate.disagreement is not None:
            dp, da = estimate.disagreement
            values += [('guidance disagreement m', f'{dp:.5f}'),
                       ('guidance disagreement deg', f'{da:.4f}')]
        if estimate is not None and estimate.error:
            values += [('estimate error', estimate.error)]
        if age is None and feedback.received:
            return Report('stroke sensors', Level.WARN,
                          f'no valid joint_states yet: {feedback.rejected_total} rejected; '
                          f'last: {feedback.last_rejection}', _strings(values))
        if age is None:
            return Report('stroke sensors', Level.OK, 'no joint_states received yet',
                          _strings(values))
        if age > settings.feedback_timeout_s:
            return Report('stroke sensors', Level.WARN,
                          f'joint_states stale: {age:.3f} s old > feedback_timeout_s '
                          f'{settings.feedback_timeout_s:g}', _strings(values))
        # Before the faults: after a failure, the held result (and its fault) is an older one.
        if estimate is not None and estimate.error:
            return Report('stroke sensors', Level.WARN,
                          f'no pose estimate: {estimate.error}', _strings(values))
        if fault is not None and not fault.isolated:
            return Report('stroke sensors', Level.ERROR,
                          f'inconsistent stroke measurements, fault not isolated: {fault.reason}',
                          _strings(values + [('fault', fault.reason)]))
        if fault is not None:
            values += [('fault cylinder', fault.cylinder), ('fault bias m', f'{fault.bias_m:.6f}'),
                       ('fault', fault.reason)]
            return Report('stroke sensors', Level.WARN,
                          f'stroke sensor of cylinder {fault.cylinder} isolated as faulty: '
                          f'bias {fault.bias_m * 1e3:+.3f} mm; estimate from the other '
                          f'{int(np.sum(result.used))}', _strings(values))
        if estimate is None:
            return Report('stroke sensors', Level.OK,
                          'joint_states fresh (estimate_pose off: strokes not tested)',
                          _strings(values))
        if estimate.disagreement is not None:
            dp, da = estimate.disagreement
            if dp > settings.estimate_disagreement_warn_m or \
                    da > settings.estimate_disagreement_warn_deg:
                return Report('stroke sensors', Level.WARN,
                              f'guidance and strokes disagree: {dp * 1e3:.2f} mm, {da:.4f} deg '
                              f'in the observed DOFs (warn at '
                              f'{settings.estimate_disagreement_warn_m * 1e3:g} mm, '
                              f'{settings.estimate_disagreement_warn_deg:g} deg)',
                              _strings(values))
        return Report('stroke sensors', Level.OK, 'stroke measurements consistent',
                      _strings(values))

    @staticmethod
    def timing(stats, rate_hz, lead_s=None, in_force=None):
        """The 'timing' report of a :class:`~shield_ik_ros.timing.TickStats` window.

        ``lead_s`` is ``trajectory_lead_s`` when ``cylinder_setpoints`` is published (None
        otherwise): setpoints written after stamp + lead are then a WARN, as a
        joint_trajectory_controller refuses them. ``in_force`` ({name: value}) are the
        writable parameters the tick runs on, listed as ``parameter <name>``.
        """
        w = stats.take_window()
        values = [('rate_hz', f'{rate_hz:g}')]
        level, message = Level.OK, 'on time'
        if w.achieved_rate_hz is None and stats.ticks_total:
            # Ticked before but (nearly) not in this window: the tick has stopped or starved.
            level, message = Level.ERROR, f'{w.ticks} ticks since the last report'
        if w.achieved_rate_hz is not None:
            values += [('achieved rate Hz', f'{w.achieved_rate_hz:.3f}'),
                       ('ticks in window', w.ticks),
                       ('missed ticks in window', w.missed),
                       ('late ticks in window', w.late),
                       ('compute p50 us', f'{w.compute_p50_us:.1f}'),
                       ('compute p99 us', f'{w.compute_p99_us:.1f}'),
                       ('compute max us', f'{w.compute_max_us:.1f}'),
                       ('start latency p50 us', f'{w.latency_p50_us:.1f}'),
                       ('start latency p99 us', f'{w.latency_p99_us:.1f}'),
                       ('start latency max us', f'{w.latency_max_us:.1f}')]
            missed_share = w.missed / (w.ticks + w.missed)
            if missed_share > 0.001 or abs(w.achieved_rate_hz - rate_hz) > 0.01 * rate_hz:
                level = Level.WARN
                message = (f'achieved {w.achieved_rate_hz:.2f} Hz of {rate_hz:g} Hz, '
                           f'{w.missed} ticks missed')
        if lead_s is not None and w.overdue and level is not Level.ERROR:
            # Also beside a rate WARN: under load is when setpoints go overdue.
            overdue = (f'{w.overdue} setpoints written after stamp + trajectory_lead_s '
                       f'({lead_s:g} s): a joint_trajectory_controller refuses them as ending '
                       'in the past; raise trajectory_lead_s')
            message = overdue if level is Level.OK else f'{message}; {overdue}'
            level = Level.WARN
        values += [('ticks total', stats.ticks_total), ('missed ticks total', stats.missed_total),
                   ('late ticks total', stats.late_total),
                   ('overdue setpoints in window', w.overdue),
                   ('overdue setpoints total', stats.overdue_total),
                   ('gc collections in window', w.gc_collections),
                   ('gc max pause in window us', f'{w.gc_max_pause_us:.1f}')]
        values += [(f'parameter {name}', value) for name, value in (in_force or {}).items()]
        return Report('timing', level, message, _strings(values))

    @staticmethod
    def ring_build(picture):
        """The 'ring build' report of a :class:`~shield_ik_ros.ring_build.MachinePicture`.

        OK while pushing or building; WARN when the smallest tail gap is within half the limit
        of it, ERROR below the limit, or at or below 0 with the limit off (the tail touches).
        """
        p = picture
        values = [('ring', p.number), ('phase', p.phase),
                  ('segments released', f'{p.segment} of {p.segments}'),
                  ('engaged count', sum(s in ('engaged', 'seated') for s in p.states)),
                  ('pose source', p.pose_source or 'none yet'),
                  ('estimate', p.estimate)]
        values += [(f'cylinder_{i + 1:02d}', state) for i, state in enumerate(p.states)]
        smallest = p.smallest_gap()
        level = Level.OK
        if p.phase == 'pushing':
            message = f'pushing against ring {p.number}'
        else:
            message = (f'building ring {p.number + 1}: {p.phase}, segment {p.segment} of '
                       f'{p.segments}')
        if smallest is not None:
            gap, cylinder, angle = smallest
            values += [('min_tail_gap_m', f'{gap:.4f}'), ('min_tail_gap_cylinder', cylinder),
                       ('min_tail_gap_clock_deg', f'{angle:.1f}')]
            limit = p.min_tail_gap_m
            where = f'tail gap {gap * 1e3:.1f} mm at cylinder {cylinder} ({angle:.0f} deg)'
            if not limit and gap <= 0.0:
                # With the limit off nothing stops the machine: a touching tail is still ERROR.
                level, message = Level.ERROR, f'{where}: the tail touches the ring ' \
                    f'(limits.min_tail_gap_m is off); {message}'
            elif limit and gap < limit:
                level, message = Level.ERROR, f'{where} below limits.min_tail_gap_m ' \
                    f'{limit * 1e3:g} mm; {message}'
            elif limit and gap < 1.5 * limit:
                level, message = Level.WARN, f'{where} near limits.min_tail_gap_m ' \
                    f'{limit * 1e3:g} mm; {message}'
            else:
                message = f'{message}; smallest {where}'
        return Report('ring build', level, message, _strings(values))


def _strings(values):
    return tuple((key, str(value)) for key, value in values)
