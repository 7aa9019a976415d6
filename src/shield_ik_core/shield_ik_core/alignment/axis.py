"""The designed tunnel axis (DTA): a plan geometry and a profile over one chainage range.

Frame ``tunnel`` (docs/alignment.md): the project's survey coordinates, x east, y north, z up
(REP-103 ENU), metres. Internally every position is relative to a local origin (the first
plan point), so that eastings and northings of 10^5-10^6 m lose no precision in differences.

Conventions of the results:

* ``heading_deg``: survey azimuth, degrees clockwise from north (grid north of the survey
  coordinates), in [0, 360): what surveyors and guidance displays read. 90 = east.
* ``grade``: ``dz/dc``, rise per metre of chainage (plan length); a grade of 0.01 is 1 %.
* ``curvature``: plan curvature (1/m), signed, positive turning left (counterclockwise seen
  from above); ``vertical_curvature``: curvature of the profile curve in the (chainage, height)
  plane, ``z'' / (1 + z'^2)^(3/2)``, positive for a sag (concave up), negative for a crest.
* ``tangent``: the unit 3D direction of increasing chainage, ``(cos h, sin h, grade)`` scaled
  to unit length, h the mathematical heading (from east, counterclockwise).
* The DTA frame at a chainage: x along the tangent, y horizontal to the left, z = x cross y
  (up, tilted back by the grade); a tunnel axis has no cant, so this frame has no roll.
"""

from dataclasses import dataclass
import numpy as np

from .errors import AlignmentError

__all__ = ['Alignment', 'AxisState', 'CHAINAGE_SLACK_M', 'azimuth_deg_from_heading']

#: A chainage up to this far outside the alignment's range (m) counts as on its end (rounding).
CHAINAGE_SLACK_M = 1e-9

_MAX_NEWTON_STEPS = 60


@dataclass(frozen=True)
class AxisState:
    """Everything the axis knows at some chainages (leading shape that of the chainages).

    Attributes
    ----------
    chainage : ndarray
        The chainages (m).
    position : ndarray, shape (..., 3)
        Point of the axis in ``tunnel`` (m).
    tangent : ndarray, shape (..., 3)
        Unit direction of increasing chainage.
    heading : ndarray
        Mathematical plan heading (rad, from east, counterclockwise).
    grade : ndarray
        ``dz/dc``.
    curvature : ndarray
        Plan curvature (1/m, positive left).
    vertical_curvature : ndarray
        Profile curvature (1/m, positive sag).
    """

    chainage: np.ndarray
    position: np.ndarray
    tangent: np.ndarray
    heading: np.ndarray
    grade: np.ndarray
    curvature: np.ndarray
    vertical_curvature: np.ndarray

    @property
    def heading_deg(self):
        """Survey azimuth (deg, clockwise from north, in [0, 360))."""
        return azimuth_deg_from_heading(self.heading)


def azimuth_deg_from_heading(heading):
    """Survey azimuth (deg clockwise from north, [0, 360)) of a mathematical heading.

    Parameters
    ----------
    heading : array-like
        Angle from east, counterclockwise (rad).

    Returns
    -------
    ndarray or float
        ``(90 - degrees(heading)) mod 360``.
    """
    az = np.mod(90.0 - np.degrees(heading), 360.0)
    return np.where(az >= 360.0, 0.0, az)      # mod may round -1e-15 up to 360.0


class Alignment:
    """The designed tunnel axis: position, direction and curvature at every chainage.

    Built by :func:`~shield_ik_core.alignment.read_landxml`,
    :func:`~shield_ik_core.alignment.read_alignment_csv` or
    :func:`~shield_ik_core.alignment.load_alignment`. Every method takes a chainage or an array
    of chainages (m) and returns arrays of that shape (a float, or a (3,) array, for a scalar).

    Parameters
    ----------
    plan : ElementPlan or SplinePlan
        Horizontal geometry in the local frame (origin subtracted).
    profile : ElementProfile or SplineProfile
        Heights over chainage.
    origin : sequence of float
        Local origin (x east, y north) in ``tunnel`` (m).
    name : str
        The alignment's name (for messages).
    source : str
        The file it came from (for messages).
    tolerance_m : float
        How far the profile's ends may lie from the plan's (m).
    profile_where : str
        How errors about the profile's range name it (``file:LINE: ProfAlign 'P'``).

    Raises
    ------
    AlignmentError
        If the profile does not cover the plan's chainage range within ``tolerance_m``, or
        reaches beyond it by more.
    """

    def __init__(self, plan, profile, origin=(0.0, 0.0), name='', source='', tolerance_m=1e-3,
                 profile_where='profile'):
        self._plan = plan
        self._profile = profile
        self.name = str(name)
        self.source = str(source)
        self.origin = np.array([float(origin[0]), float(origin[1]), 0.0])
        self.start = float(plan.start)
        self.end = float(plan.end)
        for label, value, ref, side in (('starts', profile.start, self.start, 'start'),
                                        ('ends', profile.end, self.end, 'end')):
            if abs(value - ref) > tolerance_m:
                where = 'before' if value < ref else 'after'
                what = ('PVIs outside the alignment' if (value < ref) == (side == 'start')
                        else 'no height defined there')
                raise AlignmentError(
                    f'{profile_where}: the profile {label} at chainage {value:.3f}, {where} the '
                    f'alignment {side} {ref:.3f} by {abs(value - ref):.4f} m (tolerance '
                    f'{tolerance_m:g} m): {what}')
        grid = np.clip(plan.grid, self.start, self.end)
        state = plan.evaluate(grid)
        self._grid = grid
        self._grid_xy = state.xy
        self._grid_t = np.stack([np.cos(state.heading), np.sin(state.heading)], axis=-1)

    # --- description -------------------------------------------------------------------------

    @property
    def label(self):
        """``alignment 'NAME'`` (or ``the alignment`` without a name), for messages."""
        return f"alignment '{self.name}'" if self.name else 'the alignment'

    @property
    def length(self):
        """Chainage range ``end - start`` (m): the plan length."""
        return self.end - self.start

    @property
    def plan_elements(self):
        """The horizontal elements as read (tuple of PlanElement; empty for a table)."""
        return getattr(self._plan, 'elements', ())

    @property
    def profile_segments(self):
        """The profile's grade lines and curves (tuple of ProfileSegment; empty for a table)."""
        return self._profile.segments

    def __repr__(self):
        return (f'Alignment({self.name!r}, chainage {self.start:.3f} .. {self.end:.3f} m, '
                f'{len(self.plan_elements)} plan elements)')

    # --- evaluation ----------------------------------------------------------------------------

    def _chainages(self, chainage):
        c = np.asarray(chainage, dtype=float)
        flat = c.reshape(-1)
        bad = ~np.isfinite(flat)
        if np.any(bad):
            raise AlignmentError(f'chainage {flat[bad][0]!r} is not finite')
        outside = (flat < self.start - CHAINAGE_SLACK_M) | (flat > self.end + CHAINAGE_SLACK_M)
        if np.any(outside):
            raise AlignmentError(f'chainage {flat[outside][0]:.6f} m is outside the '
                                 f'{self.label} ({self.start:.3f} .. {self.end:.3f} m)')
        return np.clip(flat, self.start, self.end), c.shape

    def state(self, chainage):
        """The axis at chainages: position, tangent, heading, grade and curvatures at once.

        Parameters
        ----------
        chainage : float or array-like
            Chainages (m) within ``[start, end]``.

        Returns
        -------
        AxisState
            Arrays of the chainages' shape (positions and tangents with a last axis of 3).

        Raises
        ------
        AlignmentError
            For a non-finite chainage or one outside ``[start, end]``, naming it and the range.
        """
        c, shape = self._chainages(chainage)
        p = self._plan.evaluate(c)
        v = self._profile.evaluate(c)
        position = np.empty((c.size, 3))
        position[:, :2] = p.xy + self.origin[:2]
        position[:, 2] = v.z
        tangent = np.stack([np.cos(p.heading), np.sin(p.heading), v.grade], axis=-1)
        tangent /= np.sqrt(1.0 + v.grade ** 2)[:, None]
        vertical = v.second / (1.0 + v.grade ** 2) ** 1.5
        return AxisState(c.reshape(shape), position.reshape(shape + (3,)),
                         tangent.reshape(shape + (3,)), p.heading.reshape(shape),
                         v.grade.reshape(shape), p.curvature.reshape(shape),
                         vertical.reshape(shape))

    def position(self, chainage, local=False):
        """Point of the axis at chainages, in ``tunnel`` (x east, y north, z up; m).

        Parameters
        ----------
        chainage : float or array-like
            Chainages (m) within ``[start, end]``.
        local : bool
            True: relative to :attr:`origin` (its x and y subtracted), with the full precision
            of the element formulas; for differences of points at survey-size coordinates.

        Returns
        -------
        ndarray, shape (..., 3)
            Positions (m).

        Raises
        ------
        AlignmentError
            For a non-finite chainage or one outside ``[start, end]``.
        """
        c, shape = self._chainages(chainage)
        out = np.empty((c.size, 3))
        out[:, :2] = self._plan.evaluate(c).xy + (0.0 if local else self.origin[:2])
        out[:, 2] = self._profile.evaluate(c).z
        return out.reshape(shape + (3,))

    def tangent(self, chainage):
        """Unit 3D direction of increasing chainage.

        Parameters
        ----------
        chainage : float or array-like
            Chainages (m).

        Returns
        -------
        ndarray, shape (..., 3)
            ``(cos h, sin h, grade) / sqrt(1 + grade^2)`` (h from east, counterclockwise).
        """
        return self.state(chainage).tangent

    def heading_deg(self, chainage):
        """Survey azimuth of the axis: degrees clockwise from north, in [0, 360).

        Parameters
        ----------
        chainage : float or array-like
            Chainages (m).

        Returns
        -------
        float or ndarray
            Azimuth (deg); 0 = north, 90 = east.
        """
        c, shape = self._chainages(chainage)
        return _scalar(azimuth_deg_from_heading(self._plan.evaluate(c).heading), shape)

    def grade(self, chainage):
        """Grade ``dz/dc``: rise per metre of chainage (plan length), not per 3D length.

        Parameters
        ----------
        chainage : float or array-like
            Chainages (m).

        Returns
        -------
        float or ndarray
            Grade (m/m; 0.01 = 1 %).
        """
        c, shape = self._chainages(chainage)
        return _scalar(self._profile.evaluate(c).grade, shape)

    def curvature(self, chainage):
        """Plan curvature: signed, positive turning left (counterclockwise seen from above).

        Parameters
        ----------
        chainage : float or array-like
            Chainages (m).

        Returns
        -------
        float or ndarray
            Curvature (1/m); 1/350 on a left-hand 350 m curve.
        """
        c, shape = self._chainages(chainage)
        return _scalar(self._plan.evaluate(c).curvature, shape)

    def vertical_curvature(self, chainage):
        """Curvature of the profile in the (chainage, height) plane, positive for a sag.

        Parameters
        ----------
        chainage : float or array-like
            Chainages (m).

        Returns
        -------
        float or ndarray
            ``z'' / (1 + z'^2)^(3/2)`` (1/m): +1/R on a sag circle of radius R.
        """
        return _scalar(self.state(chainage).vertical_curvature, np.shape(chainage))

    def frame(self, chainage):
        """Rotation of the DTA frame at chainages: ``tunnel_R_dta``, columns x, y, z.

        Parameters
        ----------
        chainage : float or array-like
            Chainages (m).

        Returns
        -------
        ndarray, shape (..., 3, 3)
            x along the tangent, y horizontal to the left, z = x cross y (up).
        """
        s = self.state(chainage)
        x = s.tangent
        y = np.stack([-np.sin(s.heading), np.cos(s.heading), np.zeros_like(s.heading)], axis=-1)
        return np.stack([x, y, np.cross(x, y)], axis=-1)

    def point_at(self, chainage, horizontal_m=0.0, vertical_m=0.0, local=False):
        """The point at a deviation from the axis: the inverse of :meth:`deviation`.

        Parameters
        ----------
        chainage : float or array-like
            Chainage of the foot of the perpendicular (m).
        horizontal_m : float or array-like
            Plan offset, positive to the right looking toward increasing chainage (m).
        vertical_m : float or array-like
            Height above the axis at that chainage (m).
        local : bool
            True: relative to :attr:`origin` (as :meth:`position`).

        Returns
        -------
        ndarray, shape (..., 3)
            The point in ``tunnel`` (m).
        """
        c, h, v = np.broadcast_arrays(*(np.asarray(a, dtype=float)
                                        for a in (chainage, horizontal_m, vertical_m)))
        _check_finite('horizontal_m', h)
        _check_finite('vertical_m', v)
        cc, shape = self._chainages(c)
        p = self._plan.evaluate(cc)
        out = np.empty((cc.size, 3))
        h, v = h.reshape(-1), v.reshape(-1)
        x0, y0 = (0.0, 0.0) if local else self.origin[:2]
        out[:, 0] = p.xy[:, 0] + h * np.sin(p.heading) + x0
        out[:, 1] = p.xy[:, 1] - h * np.cos(p.heading) + y0
        out[:, 2] = self._profile.evaluate(cc).z + v
        return out.reshape(shape + (3,))

    # --- projection ----------------------------------------------------------------------------

    def locate(self, point, extend=False):
        """Chainage of the foot of the perpendicular from a point, in plan.

        The foot is where ``(Q - P(c)) . t(c) = 0`` (Q and P in plan, t the plan tangent). A
        point near the axis has one foot; where a point has several (farther from the axis than
        a curve's radius, or an axis that bends back), the nearest is taken, and among equally
        near ones the lowest chainage.

        Parameters
        ----------
        point : array-like, shape (..., 2) or (..., 3)
            Points in ``tunnel`` (x east, y north[, z]; m); z is not used.
        extend : bool
            False (default): a point whose nearest foot lies on the extension of the start or
            end tangent (before the start, beyond the end) is an error. True: its chainage on
            that straight extension is returned (below ``start`` or above ``end``).

        Returns
        -------
        float or ndarray
            Chainages (m), the points' leading shape.

        Raises
        ------
        AlignmentError
            For a non-finite point, a wrong shape, or (``extend=False``) a point beyond the ends.
        """
        q, shape = self._points(point)
        c, outside = self._locate_local(q[:, :2] - self.origin[:2])
        if not extend and np.any(outside != 0):
            k = int(np.flatnonzero(outside)[0])
            side = 'before the start' if outside[k] < 0 else 'beyond the end'
            ref = self.start if outside[k] < 0 else self.end
            raise AlignmentError(
                f'point (x {q[k, 0]:.3f}, y {q[k, 1]:.3f}) lies {side} of the {self.label}: its '
                f'foot of perpendicular is on the extended tangent, {abs(c[k] - ref):.3f} m '
                f'from chainage {ref:.3f} (the alignment runs {self.start:.3f} .. '
                f'{self.end:.3f} m)')
        return _scalar(c, shape)

    def deviation(self, point):
        """Deviation of points from the axis, in the sign convention of guidance displays.

        Parameters
        ----------
        point : array-like, shape (..., 3)
            Points Q in ``tunnel`` (m).

        Returns
        -------
        chainage : float or ndarray
            Chainage c of the foot of the perpendicular in plan (:meth:`locate`; m).
        horizontal_m : float or ndarray
            Signed plan distance from the axis, positive to the right looking toward
            increasing chainage (m).
        vertical_m : float or ndarray
            ``Q_z - z(c)``: height above the axis at c, positive up (m).

        Raises
        ------
        AlignmentError
            As :meth:`locate` (with ``extend=False``); a point needs x, y and z.
        """
        q, shape = self._points(point, need_z=True)
        local = q[:, :2] - self.origin[:2]
        c, outside = self._locate_local(local)
        if np.any(outside != 0):
            self.locate(q[np.flatnonzero(outside)[0]])       # raises with the message
        p = self._plan.evaluate(c)
        d = local - p.xy
        horizontal = d[:, 0] * np.sin(p.heading) - d[:, 1] * np.cos(p.heading)
        vertical = q[:, 2] - self._profile.evaluate(c).z
        return _scalar(c, shape), _scalar(horizontal, shape), _scalar(vertical, shape)

    def _points(self, point, need_z=False):
        q = np.asarray(point, dtype=float)
        dims = (3,) if need_z else (2, 3)
        if q.ndim == 0 or q.shape[-1] not in dims:
            raise AlignmentError(f'point must have shape (..., {" or ".join(map(str, dims))}) '
                                 f'(x east, y north{", z up" if need_z else "[, z]"}), got shape '
                                 f'{q.shape}')
        _check_finite('point', q)
        return q.reshape(-1, q.shape[-1]), q.shape[:-1]

    def _locate_local(self, q):
        """Chainages (N,) of the nearest feet of local plan points q (N, 2), and -1 / 0 / +1
        for a foot before the start / on the axis / beyond the end (on the extended tangent)."""
        g, gxy, gt = self._grid, self._grid_xy, self._grid_t
        f = ((q[:, None, 0] - gxy[None, :, 0]) * gt[None, :, 0]
             + (q[:, None, 1] - gxy[None, :, 1]) * gt[None, :, 1])        # (N, G)
        ahead = f > 0
        # A foot in (g_i, g_i+1]: f goes from positive to <= 0 (a minimum of the distance).
        pid, gi = np.nonzero(ahead[:, :-1] & ~ahead[:, 1:])
        lo, hi = g[gi], g[gi + 1]
        flo, fhi = f[pid, gi], f[pid, gi + 1]
        c = self._refine(q[pid], lo + (hi - lo) * flo / (flo - fhi), lo, hi)
        at_start = np.flatnonzero(f[:, 0] == 0.0)
        cand_pid = np.concatenate([pid, at_start])
        cand_c = np.concatenate([c, np.full(at_start.size, g[0])])
        xy = self._plan.evaluate(cand_c).xy
        cand_d = np.hypot(*(q[cand_pid] - xy).T)
        cand_side = np.zeros(cand_pid.size, dtype=int)
        # Feet on the extended end tangents: distance to the tangent line. Within rounding
        # (CHAINAGE_SLACK_M) of the end, the foot is the end itself.
        for side, column in ((-1, 0), (1, -1)):
            ids = np.flatnonzero(f[:, column] < 0 if side < 0 else f[:, column] > 0)
            d = q[ids] - gxy[column]
            cross = d[:, 0] * gt[column, 1] - d[:, 1] * gt[column, 0]
            beyond = np.abs(f[ids, column]) > CHAINAGE_SLACK_M
            cand_pid = np.concatenate([cand_pid, ids])
            cand_c = np.concatenate([cand_c, g[column] + np.where(beyond, f[ids, column], 0.0)])
            cand_d = np.concatenate([cand_d, np.abs(cross)])
            cand_side = np.concatenate([cand_side, np.where(beyond, side, 0)])
        order = np.lexsort((cand_c, cand_d, cand_pid))
        first = order[np.unique(cand_pid[order], return_index=True)[1]]
        return cand_c[first], cand_side[first]

    def _refine(self, q, c, lo, hi):
        """Roots of f(c) = (q - P(c)) . t(c) in [lo, hi]: Newton steps kept inside the bracket,
        bisection where a step would leave it."""
        if c.size == 0:
            return c
        for _ in range(_MAX_NEWTON_STEPS):
            p = self._plan.evaluate(c)
            d = q - p.xy
            cos_h, sin_h = np.cos(p.heading), np.sin(p.heading)
            f = d[:, 0] * cos_h + d[:, 1] * sin_h
            normal = -d[:, 0] * sin_h + d[:, 1] * cos_h
            slope = -p.speed + p.curvature * p.speed * normal
            lo = np.where(f > 0, c, lo)
            hi = np.where(f > 0, hi, c)
            with np.errstate(divide='ignore', invalid='ignore'):
                step = f / slope
            new = c - step
            small = np.abs(step) <= 1e-12 + 4 * np.finfo(float).eps * np.abs(c)
            inside = (new >= lo) & (new <= hi) & np.isfinite(new)
            new = np.where(small | inside, new, 0.5 * (lo + hi))
            c = np.where(f == 0, c, new)
            if np.all(small | (f == 0)):
                break
        return c


def _check_finite(name, value):
    value = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(value)):
        bad = value.reshape(-1)[~np.isfinite(value.reshape(-1))][0]
        raise AlignmentError(f'{name} has a non-finite value ({bad!r}): expected finite numbers')


def _scalar(values, shape):
    values = np.asarray(values).reshape(shape)
    return float(values) if shape == () else values
