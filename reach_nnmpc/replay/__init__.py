"""Replays of recorded bags, and the ``replay://`` pyserial port they run on.

- ``protocol_replay``: the ``replay://BAG`` pyserial URL handler (recorded serial bytes back through a real port);
  ``reach_nnmpc/__init__.py`` names this package in ``serial.protocol_handler_packages``, so pyserial imports the
  handler when a ``replay://`` URL is opened;
- ``driver``: the byte-exact driver replay (``replay_driver``), its comparisons in ``driver_checks``;
- ``controller``: the controller replay (``replay_controller``: every recorded solve checked, portable; or
  re-solved exactly), the records it reads in ``recorded_solves``;
- ``report``: what a replay found, and how it prints; ``recorded``: a bag's messages as the replays read them.
"""
