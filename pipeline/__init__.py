"""crackle: procedural cracks and fractures on 3D objects (Desbenoit, Galin, Akkouche 2005).

Data flow, one module per stage: scene -> crack pattern (:mod:`pipeline.pattern`,
:mod:`pipeline.profile`, :mod:`pipeline.template`, :mod:`pipeline.synthesis`,
:mod:`pipeline.atlas`) -> skeleton on the surface -> carving volume -> cracked mesh ->
Mitsuba scene -> EXR.
"""

__version__ = "0.1.0"
