"""The whole chain (``pacp pipeline``): scenario → allocation → each sender's codec → each receiver's decoder.

System integration above the codec (:mod:`pacp_codec`) and the optimiser
(:mod:`pacp_optimizer`), below the command line: :mod:`pacp_pipeline.run` runs
the chain in named stages, :mod:`pacp_pipeline.outputs` holds what it writes
(``pipeline.json``'s units and definitions, the CSV, the plot),
:mod:`pacp_pipeline.camera` the frames the senders' cameras produce.
"""
