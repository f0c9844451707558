"""RunBot simulated in MuJoCo, seen through the same volts as the real board (``sim://``)."""
