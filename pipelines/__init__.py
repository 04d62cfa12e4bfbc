"""gazewoz' pure core: messages, sessions and (stage by stage) the Read pipeline.

Nothing in here imports a UI library (viser, rerun); only ``pipelines.session`` touches files.
"""
