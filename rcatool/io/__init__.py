"""Reading logs: file formats, column mapping, units, chunked records, input discovery.

Only this package touches log file formats. Entry points:
:func:`rcatool.io.reader.read_log` (one log in memory) and
:class:`rcatool.io.chunks.RecordReader` (a long record chunk by chunk).
"""
