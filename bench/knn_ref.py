"""FAISS exact search (IndexFlatL2, f32), the reference that ropeline's kNN bench
(stages/index/benches/knn.rs) times in the same run on the same vectors.

Usage: knn_ref.py DATA QUERIES DIM BATCH [BATCH ...]  (prints one JSON object on stdout)

DATA and QUERIES are raw u8 files of DIM-byte rows (the index's thumbnail pairs and the bench's
queries); both are converted to f32, as a FAISS user would store them. For each BATCH, the first
BATCH queries are searched for their nearest neighbour (k = 1), repeated until about 3 s have
passed (at least once). OUTPUT: {"faiss": version, "threads": OpenMP threads, "results":
[{"batch": B, "queries_per_s": Q, "runs": R}]}.
"""

import json
import sys
import time

import faiss
import numpy as np


def main():
    data_path, query_path, dim = sys.argv[1], sys.argv[2], int(sys.argv[3])
    batches = [int(b) for b in sys.argv[4:]]
    data = np.fromfile(data_path, dtype=np.uint8).reshape(-1, dim).astype(np.float32)
    queries = np.fromfile(query_path, dtype=np.uint8).reshape(-1, dim).astype(np.float32)
    index = faiss.IndexFlatL2(dim)
    index.add(data)
    results = []
    for batch in batches:
        q = np.ascontiguousarray(queries[:batch])
        index.search(q, 1)  # warm-up: pages, thread pool
        runs, start = 0, time.perf_counter()
        while runs < 1 or time.perf_counter() - start < 3.0:
            index.search(q, 1)
            runs += 1
        secs = (time.perf_counter() - start) / runs
        results.append(
            {
                "batch": batch,
                "queries_per_s": batch / secs,
                "runs": runs,
            }
        )
    json.dump(
        {"faiss": faiss.__version__, "threads": faiss.omp_get_max_threads(), "results": results},
        sys.stdout,
    )


if __name__ == "__main__":
    main()
