"""The one error type of the alignment package."""

__all__ = ['AlignmentError']


class AlignmentError(ValueError):
    """A designed tunnel axis that cannot be read or used, as one line for people.

    File errors start with ``file:LINE:`` and name the element (``Curve 'C1'``, or ``Curve #3``
    when it has no name), e.g. ``drive.xml:42: Curve 'C1': length 120.0 disagrees with
    radius*angle 119.2 (m)``. Run-time errors name the value and the accepted range.
    """


def pair(a, b):
    """Two numbers as strings with the fewest decimals (at least one) that tell them apart."""
    for decimals in range(1, 10):
        x, y = f'{a:.{decimals}f}', f'{b:.{decimals}f}'
        if x != y:
            return x, y
    return repr(float(a)), repr(float(b))
