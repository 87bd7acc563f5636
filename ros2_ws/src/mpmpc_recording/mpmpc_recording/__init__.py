"""MCAP recordings: the recorder (mpmpc-record), reader, replay and report."""
