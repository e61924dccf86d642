"""The station's recordings: MCAP files of its loop, its states and its operator's actions
(:mod:`app.recording.recorder`), read back by :mod:`app.recording.reader`."""
