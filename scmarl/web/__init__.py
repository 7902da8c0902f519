"""``scmarl serve``: a web page and a JSON API for one field (the ``[web]`` extra: FastAPI and
uvicorn).

The page shows the zones, today's recommendation with its reasons, the θ_RZ history and
projection against the band (a PNG drawn on the server), the season so far, and a form to
post a day's readings; the API gives the same as JSON and takes batches of readings
(:mod:`scmarl.web.app`). The checks of a posted reading are in :mod:`scmarl.web.readings`, the
HTML in :mod:`scmarl.web.page`, the command line in :mod:`scmarl.web.cli`.

Importing this package imports nothing (the command line's parser stays light); the app is
``scmarl.web.app.create_app``.
"""
