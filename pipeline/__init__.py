"""crackle: procedural cracks and fractures on 3D objects (Desbenoit, Galin, Akkouche 2005).

The package's floors follow the data flow; a module imports only from its own floor or below:

* :mod:`pipeline.errors`, :mod:`pipeline.atomic`: the exception hierarchy and atomic writes.
* :mod:`pipeline.crack`: template crack models ``F = {P, C}`` (paper, Section 2): patterns,
  profiles, templates, synthesis, the atlas.
* :mod:`pipeline.geometry`: cracks on objects (Sections 3-4): surfaces, skeletons, carving
  volumes, carriers, the Boolean, mesh files, propagation, primitives (numpy, no renderer).
* :mod:`pipeline.scene`: the renderer-agnostic scene model and its loader.
* :mod:`pipeline.render`: renderers behind one interface (Mitsuba), EXR files.
* :mod:`pipeline.stages`: the stages chained per crack, per frame, per sequence.
* :mod:`pipeline.cli`: the ``crackle`` command.
"""

__version__ = "0.1.0"
