"""Studies built on the runner's cells: the paper's reproduction and the scale study."""
