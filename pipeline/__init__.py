"""crackle: procedural cracks and fractures on 3D objects (Desbenoit, Galin, Akkouche 2005).

The package's floors follow the data flow; a module imports only from its own floor or below:

* :mod:`pipeline.errors`, :mod:`pipeline.atomic`, and the registries :mod:`pipeline.materials`,
  :mod:`pipeline.layers`, :mod:`pipeline.validation`: the exception hierarchy, atomic writes,
  material kinds, EXR layers, checks of user input.
* :mod:`pipeline.crack`: template crack models ``F = {P, C}`` (paper, Section 2): patterns,
  profiles, templates, synthesis, the atlas.
* :mod:`pipeline.geometry`: cracks on objects (Sections 3-4): surfaces, skeletons, carving
  volumes, carriers, the Boolean, mesh files, propagation, primitives (numpy, no renderer).
* :mod:`pipeline.scene`: the renderer-agnostic scene model and its loader.
* :mod:`pipeline.render`: renderers behind one interface (Mitsuba), EXR files;
  :mod:`pipeline.preview` (pictures, contact sheets and movies of EXR frames); and
  :mod:`pipeline.export` (what the frames render, as a USD stage or per-frame meshes).
* :mod:`pipeline.stages`: the stages chained per crack, per frame, per sequence.
* :mod:`pipeline.check`: frames against references (diff, reference sets, reports); and
  :mod:`pipeline.edit` (``crackle edit``: the scene file's document and history, the editing
  session over the stage graph, the browser page).
* :mod:`pipeline.cli`: the ``crackle`` command.

``tests/test_codebase.py`` enforces these floors, imports inside functions included.
"""

__version__ = "0.1.0"
