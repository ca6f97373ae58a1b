"""The project's one exception type.

Every user-facing failure (bad sizes, wrong types, unreadable files, NaN where a value
is needed, an empty mask, no highlights, an unreachable database) raises
:class:`StereofxError`. It subclasses :class:`ValueError` so callers that already catch
``ValueError`` keep working. Messages name the parameter, what was expected and what
arrived, e.g. ``"right image is 640×480 but left is 641×480"``. The command line turns
it into one line on stderr and exit status 2.
"""

from __future__ import annotations


class StereofxError(ValueError):
    """A clear, user-facing error: bad input, bad option or unavailable resource."""
