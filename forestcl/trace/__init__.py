"""forestcl.trace: the ray tracer: the kernel contract (layout.py), the accels and builders
by name (registry.py), device and program (device.py), acceleration structures and their
builders (accel.py, bvh.py, build.py), scenes and skies (scene.py, sky.py), the Renderer
(render.py), the device check (selftest.py) and a forester's measures of lone trees by
tracing (measure.py).

Imports nothing itself: each module says what it may import.
"""
