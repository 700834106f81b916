"""The model: species and their mixes, tree growth (the paper's pipe model), stands of trees
grown together, placement, terrain and the Forest that puts them together.

Imports the shared modules and geometry/; nothing from trace/ or app/.
"""
