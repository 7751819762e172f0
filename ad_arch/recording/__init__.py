"""Recording, replay and viewing: MCAP files and a live Foxglove bridge, as rosbag2 is for ROS 2.

    recorder   Recorder: zenoh samples -> an MCAP file, one lossless channel per key (+ Foxglove views)
    reading    read_contents, iter_messages: a recording read back with the mcap reader (also one cut short)
    replayer   Replayer: a recording published again, with its timing, answering latest-value queries
    info       format_info: what `ad info` prints
    foxglove   FoxgloveConverter: messages -> foxglove.RawImage, PoseInFrame, LaserScan, Log, ...
    bridge     FoxgloveBridge: the live system on foxglove-sdk's WebSocket server
    cli        the `ad record`, `ad replay`, `ad info` and `ad foxglove` commands

The ``mcap`` and ``foxglove-sdk`` packages are the ``record`` extra; this package imports none of
its modules, so ``ad --help`` loads only :mod:`ad_arch.recording.cli`.
"""
