"""The live view of ``fidtrack live --serve``: a read-only web page served while the run goes on.

:mod:`fidtrack.vision.app.view.server` is the server (the standard library's ``http.server``, Server-Sent
Events for the record stream); ``index.html``, ``view.js`` and ``view.css`` beside it are the page, shipped
as package data (no CDN, no external URL: the page works with no internet).
"""
