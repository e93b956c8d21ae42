"""Results files: incremental HDF5 writer and reader (:mod:`ancflex.io.results`)."""
from .results import ResultsWriter, read_metadata, read_results

__all__ = ["ResultsWriter", "read_metadata", "read_results"]
