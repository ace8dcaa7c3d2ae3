"""The jobs a user asks for: ``run`` one case (:mod:`.run`, with the ``auto``
fidelity choice of :mod:`.fidelity`), ``compare`` backends, ``render`` a DEM
input, ``sweep`` many cases."""
