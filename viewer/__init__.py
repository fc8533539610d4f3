"""The viser web viewer and USD export of eco (installed as ``eco.viewer``); reads run directories only."""
