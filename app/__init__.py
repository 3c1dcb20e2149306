"""The application layer: experiments built from specifications, their commands and outputs.

Robot-agnostic; it sits below :mod:`robots` (the concrete robots) and above :mod:`rbc`,
:mod:`controllers`, :mod:`estimators`, :mod:`viz`, :mod:`urdf` and :mod:`realtime`, and never
imports :mod:`robots`.
"""
