"""The editor's recipe format lives in :mod:`reference.recipe` (the CLI must not import the web stack)."""

from reference.recipe import *  # noqa: F401,F403
from reference.recipe import __all__  # noqa: F401
