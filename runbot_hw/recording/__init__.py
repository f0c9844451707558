"""MCAP recording: the writer thread, the topic schemas, a reader that survives unfinished files.

All times are integer nanoseconds. ``log_time`` is CLOCK_REALTIME when the tick was recorded;
``publish_time`` is the board sample's own ``t_ns``; ``sequence`` is the tick number.
"""
