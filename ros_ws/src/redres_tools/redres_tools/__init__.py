"""redres_tools: the ``redres`` command line, bag I/O, recorder and launcher."""

__version__ = "0.1.0"
