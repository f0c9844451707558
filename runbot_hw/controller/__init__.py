"""The pure control tick: the data between stages (``frames``), the calibration (board volts
to degrees and back, the first and last stage), the ``stages`` and the ``pipeline`` that is the
one place their order is written. No I/O, no wall clock."""
