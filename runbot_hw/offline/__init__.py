"""Work on recorded data and robots at rest: ``replay`` (a log through the stages again),
``im_training`` (the internal model from logs), ``fann_files`` (FANN 2.x networks),
``calibrate`` (measuring a robot in its jig) and ``plots``."""
