"""``crackle edit`` (issue 35): place, shape, time and look at cracks interactively, in the browser.

* :mod:`~pipeline.edit.document`: the scene file as a style-preserving TOML document, its history;
* :mod:`~pipeline.edit.session`: a scene being edited, its geometry through the render's stage graph
  and cache, previews;
* :mod:`~pipeline.edit.worker`: background work where the latest request wins;
* :mod:`~pipeline.edit.server`: the page (viser), its controls and clicks.
"""
