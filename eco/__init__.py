"""eco: evolving endoskeletal soft robots with an embodiment-conditioned mixture of experts.

Layers, lowest first (a layer never imports a higher one; ``tests/test_import_layers.py`` holds
the full order): ``eco.config`` -> ``eco.morph`` -> ``eco.genome`` -> ``eco.sim`` -> ``eco.policy``
-> ``eco.tasks`` -> ``eco.env`` -> ``eco.rl`` -> ``eco.evo`` -> ``eco.run`` -> ``eco.analysis``,
``eco.sweep``, ``eco.bench``; ``eco.viewer`` only reads run directories.
"""

__version__ = "0.1.0"
