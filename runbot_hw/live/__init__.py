"""The live view in Foxglove: ``view`` starts and feeds the server process, ``server`` serves
the log's topics over the Foxglove WebSocket protocol, ``layout`` is the shipped layout."""
