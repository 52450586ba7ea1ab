"""Calibration from the dashboard: the wizard's server side.

``session.py`` keeps what the wizard captured (the empty frame, frame pairs at each known
spot), ``fit.py`` fits and scores it the way ``tof-tracker calibrate`` does, ``applied.py``
applies an accepted fit to the running service and keeps it across restarts, ``routes.py``
is the REST API (``/api/calibration...``). The long steps are jobs (app/jobs/calibration.py).
"""
