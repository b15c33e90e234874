"""Exporting what a scene's frames rendered: the shot as a USD stage (:mod:`pipeline.export.usd`,
the only module that imports ``pxr``), or a folder of per-frame meshes; the renderer-independent
arrays both write come from :mod:`pipeline.export.shot` (numpy only)."""
