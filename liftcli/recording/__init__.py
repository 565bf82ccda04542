"""Session recordings: Protobuf-encoded MCAP files (schemas, writer, reader, recovery).

One way in for reading: :func:`liftcli.recording.reader.open_recording` (metadata, message
counts, decoded messages, columns of a topic, completeness and the problem); ``logs recover``
uses the recovery scan beneath it (:func:`liftcli.recording.mcapio.scan`). The format's
constants and the damage policy live once, in :mod:`liftcli.recording.mcapio`.

Importing this package is cheap; ``mcap``, ``numpy`` and ``protobuf`` are imported by the
functions that use them, so ``liftcli --help`` never loads them.
"""
