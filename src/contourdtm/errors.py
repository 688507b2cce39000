"""Errors a user can act on.

Every error the package raises for bad input is a :class:`InputError`: one line
that names the problem and, where there is one, the feature id and coordinates.
The CLI prints it as ``Error: <message>`` and exits with status 2.
"""
from __future__ import annotations

__all__ = ["ContourDTMError", "InputError"]


class ContourDTMError(Exception):
    """Base class of the package's own errors."""


class InputError(ContourDTMError, ValueError):
    """Bad input: the message says what, which feature, and where.

    Parameters
    ----------
    message : str
        What is wrong, in one line.
    fid : int, optional
        Feature id in the source layer.
    xy : (float, float), optional
        Map coordinates of the problem.
    """

    def __init__(self, message: str, fid=None, xy=None):
        self.fid = fid
        self.xy = xy
        parts = [message]
        if fid is not None:
            parts.append(f"feature {fid}")
        if xy is not None:
            parts.append(f"at ({xy[0]:.3f}, {xy[1]:.3f})")
        super().__init__(", ".join(parts) if len(parts) > 1 else message)
