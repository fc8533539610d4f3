"""eco: evolving endoskeletal soft robots with an embodiment-conditioned mixture of experts.

Layers, lowest first (a layer never imports a higher one):
``eco.config`` -> ``eco.genome`` -> ``eco.morph`` -> ``eco.sim`` -> ``eco.policy`` -> ``eco.rl``
-> ``eco.evo`` -> ``eco.run`` -> ``eco.analysis``; ``eco.viewer`` only reads run directories.
"""

__version__ = "0.1.0"
