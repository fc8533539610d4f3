"""Warp kernels of eco (installed as ``eco.kernels``): ``@wp.kernel`` / ``@wp.func`` only, one module per concern."""
