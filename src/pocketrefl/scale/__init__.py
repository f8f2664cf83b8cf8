"""Speed and scale: tile-streamed, resumable reconstructions, on Dask for big jobs (docs/scale.md).

* :mod:`.tiles`: the tile layout of a target map (owned rectangles, windows with a halo);
* :mod:`.store`: the on-disk, tile-major store of the sampled target sequences;
* :mod:`.run`: a capture reconstructed tile by tile, resumable, locally or on a Dask cluster;
* :mod:`.batch`: many captures, skipping those already done.
"""
