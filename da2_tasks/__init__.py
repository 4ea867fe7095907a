"""DA² pipeline library: pure kernels (geometry, sampling, measures, rendering), mesh I/O and
warehouse I/O. Nothing here imports ``flows``; heavy optional libraries (pyrender, torch) are
imported inside the functions that need them."""

__version__ = "0.1.0"
