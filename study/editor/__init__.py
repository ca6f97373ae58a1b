"""The interactive effect editor (``stereofx edit``, issue 12): a local web page over one stereo pair.

* :class:`~study.editor.session.EditSession` — the state (pair, depth, preview, recipe, history, jobs);
* :func:`~study.editor.server.create_app` — the Starlette app (session token, validation);
* :mod:`study.editor.recipe` — re-exports :mod:`reference.recipe` (the format the CLI replays).
"""

__all__ = ["EditSession", "create_app"]


def __getattr__(name):
    if name == "EditSession":
        from .session import EditSession

        return EditSession
    if name == "create_app":
        from .server import create_app

        return create_app
    raise AttributeError(name)
