"""Row-wise vector arithmetic that stays off BLAS.

`a @ v` on an (m, 3) array calls OpenBLAS's gemv, whose worker threads then spin between
calls: on this 2-core machine they took 2.2 of 5.1 CPU seconds of a 256-sample Cornell
bake and left gibake's second ray thread nothing to run on.  Three multiply-adds over the
columns cost the same single-threaded and never wake BLAS.
"""

import numpy as np


def dot(a, b):
    """Row-wise dot products of (..., 3) arrays, either side broadcasting (a (3,) vector
    against (m, 3) rows, say): (...,)."""
    a = np.asarray(a)
    b = np.asarray(b)
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def rows_times_frames(local, frames):
    """(r, s, 3) local vectors through per-row frames (r, 3, 3) (rows tangent, bitangent,
    normal): world = local @ frame per row, as (r, s, 3), in float32 like the inputs."""
    local = np.asarray(local, np.float32)
    frames = np.asarray(frames, np.float32)
    return (local[..., 0:1] * frames[:, None, 0, :] + local[..., 1:2] * frames[:, None, 1, :]
            + local[..., 2:3] * frames[:, None, 2, :])
