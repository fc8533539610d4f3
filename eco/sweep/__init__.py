"""Sweeps: every condition x seed of a sweep file as normal run directories (``python -m eco.sweep``).

``eco.sweep.spec`` reads and validates sweep files, ``eco.sweep.sweepdir`` keeps the sweep
directory, ``eco.sweep.trials`` plans and runs one trial (a ``python -m eco.run`` subprocess),
``eco.sweep.executors`` runs trials on a local pool or on Ray, ``eco.sweep.table`` shows them.
Above ``eco.run`` in the layers: it reads run directories and starts ``eco.run`` processes.
This module imports nothing, so that the per-trial launcher (``eco.sweep.child``) starts fast.
"""
