"""The viser web viewer and USD export of eco (installed as ``eco.viewer``); reads run directories only.

- ``app``: the viewer page (``python -m eco.view RUN_DIR``), ``view_cli`` its command line;
- ``usd``: ``design_to_usd(spec, path, rollout=None)`` and the usdchecker validators; ``export_cli``:
  ``python -m eco.export``;
- ``rundata``: a run directory as the viewer sees it (tolerates runs being written);
- ``mesh``: voxel surface extraction (exposed faces, one mesh per bone and one for soft tissue);
- ``charts``: inline SVG bars (routing, genotype, expert usage);
- ``browser``, ``screenshot``: headless Chromium over the DevTools protocol (tests, README image);
- ``demo_run``: a synthetic run directory for tests and screenshots.

Nothing here imports eco.rl or eco.evo; viser and pxr are imported only when a page or stage is made.
"""
