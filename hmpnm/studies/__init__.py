"""Studies built from many jobs: the paper's reproduction report and the
speed–accuracy chart."""
