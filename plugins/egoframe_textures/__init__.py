"""Built-in ground textures: ``rug``, ``grids``, ``color_dots``, ``grass`` (procedural) and ``image``
(a user's picture file).

Every procedural texture is seeded, seamlessly tileable (periodic FFT noise and primitives drawn
with wrap-around), has a metric scale (``texel_size`` metres per texel) and is cached in-process
(LRU) and optionally on disk (``cache_dir`` or ``$EGOFRAME_TEXTURE_CACHE``).
"""
