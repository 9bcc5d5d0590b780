"""Match a collection of pairs on Dask: one laptop (a LocalCluster) or a cluster, resumable.

    from gem_viewer.batch import read_pairs, run_batch
    rows = run_batch(read_pairs("pairs.csv"), GemParameters.preset("non-isometric"), "out/", workers=2)
"""

from .cluster import connect, dashboard, silence_exit
from .pairs import BatchError, BatchPair, read_pairs
from .runner import run_batch

# connect and dashboard: gem-bench runs its pairs on the same kind of cluster
__all__ = ["BatchError", "BatchPair", "connect", "dashboard", "read_pairs", "run_batch", "silence_exit"]
