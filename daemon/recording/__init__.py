"""Recording: ``recorder`` (MCAP writer + the ``RecordSink`` seam), ``foxglove`` (schemas and
message builders), ``topics`` (topic names and their schemas), ``logread`` (the reader that
salvages cut files)."""
