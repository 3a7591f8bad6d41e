"""Session recordings in formats other tools read: MCAP with Foxglove's schemas (:mod:`.mcap_session`).

The session interface (:mod:`hisar.session`) picks the format by the file's suffix: ``.mcap`` here,
JSON Lines otherwise. :mod:`.foxglove_messages` turns one cycle's state into Foxglove messages; it is
the one place that knows their field names. Needs the ``mcap`` extra (``pip install .[mcap]``).
"""
