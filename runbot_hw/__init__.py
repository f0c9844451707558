"""runbot_hw: the RunBot controller daemon and everything above the board.

The data flow, one room per stage (each imports only the rooms before it): ``controller``
(the pure tick: calibration at both ends, the stages, the pipeline), ``config`` (the run config
and the shipped files), ``recording`` (MCAP writer and reader), ``live`` (the Foxglove view),
``daemon`` (the asyncio process, the control loop on its own thread, safety, the control
socket), ``offline`` (replay, IM training, FANN files, calibration, plots), ``experiment`` (the
paper's experiments on the simulated robot) and ``cli`` (the ``runbot`` command, the only
package that prints). The boards are ``firmware_io``.
"""

__version__ = "0.2.0"
