"""Report writers: JSON (machines), terminal text, Markdown and HTML (people).

Every writer reads only the plain :class:`rcatool.diagnosis.result.Diagnosis` (and its
``to_report()`` dict), never the engine.
"""
