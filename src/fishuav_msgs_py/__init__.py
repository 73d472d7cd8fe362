"""fishuav_msgs_py: the message contract — topic names, QoS profiles, frame ids and codecs."""
