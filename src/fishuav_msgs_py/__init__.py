"""fishuav_msgs_py: the message contract — topic names, QoS profiles, frame ids and codecs.

- :mod:`fishuav_msgs_py.names` — every topic name and frame id
- :mod:`fishuav_msgs_py.qos` — the QoS profile of every topic
- :mod:`fishuav_msgs_py.codecs` — pure conversions between core arrays and std messages
"""
