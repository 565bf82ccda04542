"""Session recordings: Protobuf-encoded MCAP files (schemas, writer, reader, recovery).

Importing this package is cheap; ``mcap`` and ``protobuf`` are imported by the functions that
use them, so ``liftcli --help`` never loads them.
"""
