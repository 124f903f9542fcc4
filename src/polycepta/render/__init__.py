"""Tracking results drawn onto their frames, for people to look at (not I/O of results).

* :mod:`~polycepta.render.draw`: colours, tags, trails and captions on one frame;
* :mod:`~polycepta.render.sinks`: video, GIF and frame-folder outputs, written atomically;
* :mod:`~polycepta.render.render`: whole sequences (``render_sequence``, ``render_comparison``).

Nothing is imported here, so that importing one module does not load OpenCV or Pillow.
"""
