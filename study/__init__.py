"""stereofx study kit: build, serve, store and analyse 2AFC perceptual studies (thesis ch. 7).

Modules: :mod:`study.design` (manifest, randomised trial plans), :mod:`study.stimuli`
(studies made for you), :mod:`study.server` (Starlette app factory), :mod:`study.storage`
(all SQL, SQLite and PostgreSQL), :mod:`study.analysis` (tests and models),
:mod:`study.report` (HTML report), :mod:`study.cli` (``stereofx study ...``).
"""
