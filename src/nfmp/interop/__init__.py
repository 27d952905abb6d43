"""Demonstrations from the formats robot teams keep them in, and back: ``nfmp import lerobot|robomimic|rosbag`` and
``nfmp export lerobot``.

One module per format (:mod:`nfmp.interop.lerobot_import`, :mod:`nfmp.interop.lerobot_export` with their shared
layout in :mod:`nfmp.interop.lerobot_layout`, :mod:`nfmp.interop.robomimic`, :mod:`nfmp.interop.rosbag` with depth
scenes in :mod:`nfmp.interop.rosbag_depth`), the helpers they share in :mod:`nfmp.interop.common` and the video
frames in :mod:`nfmp.interop.video`; :mod:`nfmp.interop.cli` adds the commands to the ``nfmp`` parser. Nothing here
imports a format's library (pyarrow, PyAV, h5py, rosbags) until a command runs: each is an optional extra, and a
missing one is named in the error.
"""
