"""The ``stereofx`` command line; the library lives in ``reference``, ``synth``,
``evaluation`` and ``study``."""

__version__ = "0.1.0"
