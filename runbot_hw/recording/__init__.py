"""MCAP recording: ``writer`` (the writer thread), ``schemas`` (topics and JSON schemas),
``reader`` (a CRC-checking linear reader of any valid MCAP file, unfinished ones included, and
the log tools: describe, messages, merge, recover).

All times are integer nanoseconds. ``log_time`` is CLOCK_REALTIME when the tick was recorded;
``publish_time`` is the board sample's own ``t_ns``; ``sequence`` is the tick number.
"""
