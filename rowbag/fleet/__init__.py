"""Many bags, one machine or a Ray cluster: discovery of bags in directory trees, one job per
bag on the local process pool or as Ray tasks, outputs that appear only when complete, skipping
finished bags, the overall progress display and the runs table (runs.parquet / runs.csv)."""
