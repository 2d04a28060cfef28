"""kdpar: a scene-file driven renderer built on KD-tree based parallel adaptive sampling.

The sampler is the two-level kd-tree of Liu, Wu and Zheng, "KD-tree based parallel
adaptive rendering" (The Visual Computer, 2012). See ``README.md`` for the config format
and ``kdpar.render`` for the pipeline.
"""

__version__ = "0.1.0"
