"""runbot_hw: the RunBot controller daemon and everything above the board."""

__version__ = "0.1.0"
