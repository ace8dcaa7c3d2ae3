"""The DEM engines (YADE, LIGGGHTS): a shared client (:mod:`.client`) driving each
engine in a worker process over framed pipes, and the templates of their inputs."""
