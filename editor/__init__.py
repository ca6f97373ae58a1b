"""The interactive effect editor (``stereofx edit``, issue 12): a local web page over one stereo pair.

* :class:`~editor.session.EditSession` — the state (pair, depth, preview, recipe, history, jobs);
* :func:`~editor.server.create_app` — the Starlette app (session token, validation);
* the recipe format (what the editor exports and the CLI replays) is :mod:`reference.recipe`.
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
