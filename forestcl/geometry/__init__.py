"""Geometry: the triangle arrays the kernels read (mesh), the bark's tubes (tube), instanced
geometry (instances) and files for other programs (export).

Imports the shared modules (params, hashing, files) only; nothing from model/, trace/ or app/.
"""
