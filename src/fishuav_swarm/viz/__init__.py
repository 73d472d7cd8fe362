"""What a user sees: figures, the GIF and the report of a run directory (``plot``), the live Foxglove view
(``foxglove_view``) and the terminal progress bar (``progress``).

The world node and the reference engine use ``progress`` and ``foxglove_view``; ``plot`` only reads run
directories. Nothing here imports the nodes, the engine or the launch layer.
"""
