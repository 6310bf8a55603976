"""One lock per process around the package's work on Drake contexts it caches.

The models are loaded once per process (robots/plant_system.py, benchmark/instances.py) and each keeps
one plant context, which every problem built on the model evaluates in turn; a solver's program is
rebound as it runs. Two threads in either at once read each other's positions (wrong answers, no
error) or race in the program's bindings. ``DRAKE_LOCK`` is taken by every solve and validation:
a solve in a second thread waits for the first and gets the answer it would get alone. For solves
in parallel use processes (the bench runs each trial in one of its own).
"""

from __future__ import annotations

import threading

DRAKE_LOCK = threading.RLock()
