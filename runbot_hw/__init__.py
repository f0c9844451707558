"""runbot_hw: the RunBot controller daemon and everything above the board.

The data flow: a board's raw sample → ``pipeline`` (the ``stages``: sensor neurons, leg
network, internal model, body controller, with ``calibration`` at both ends) → the board's
command, paced by ``loop`` on the control thread, supervised by ``daemon`` (asyncio,
``service``: control socket and sd_notify; ``commands``: the run-time commands; ``safety``:
faults; ``realtime``), logged by ``recording``. Offline: ``replay``, ``train`` (the internal
model), ``calibrate``, ``fann``; in simulation ``trial``, ``experiments``, ``report``,
``plots``. ``session`` builds a pipeline and log metadata from a ``config``; ``cli`` is the
``runbot`` command, the only package that prints.
"""

__version__ = "0.1.0"
