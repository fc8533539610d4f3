"""The report's figures, one module per figure of the paper (matplotlib, Figure objects, no pyplot)."""
