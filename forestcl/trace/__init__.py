"""forestcl.trace: the ray tracer: the kernel contract (layout.py), device and program
(device.py), acceleration structures and their builders (accel.py, bvh.py, build.py), scenes
and skies (scene.py, sky.py) and the Renderer (render.py).

Imports nothing itself: each module says what it may import.
"""
