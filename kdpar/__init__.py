"""kdpar: a scene-file driven renderer built on KD-tree based parallel adaptive sampling.

The sampler is the two-level kd-tree of Liu, Wu and Zheng, "KD-tree based parallel
adaptive rendering" (The Visual Computer, 2012). See ``README.md`` for the config format
and ``kdpar.render`` for the pipeline.

numpy asks Linux for transparent huge pages for every array of 4 MB or more (``madvise``)
unless ``NUMPY_MADVISE_HUGEPAGE=0``, read when numpy is imported. kdpar sets that default
when it is imported before numpy (the CLI, the workers; an explicit setting wins): here a
whole-image array's first touch took 1.3-1.7 s for 200 MB with huge pages and 0.07 s
without, and a 1 M pixel render's replan 1.19 s against 0.28 s (docs/design.md).
"""

import os as _os
import sys as _sys

if "numpy" not in _sys.modules:
    _os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")

__version__ = "0.1.0"
