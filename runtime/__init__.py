"""The live loop, the command line, sinks, file formats and the shared frame types."""
