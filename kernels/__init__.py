"""OpenCL C sources of the ray tracer, read with importlib.resources (see forestcl/trace/device.py)."""
