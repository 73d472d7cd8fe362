"""The launch layer: the ROS graph of a run (``graph``), its runner (``launcher``), the pre-forking starter
(``zygote``) and the worker processes (``worker``), with the multi-host parts (``launcher.Part``).

Layering: cores ← nodes / engine ← launch ← the commands (``run``, ``sweep``). Nothing below imports this.
"""
