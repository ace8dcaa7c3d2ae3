"""Grain packs and the pore networks derived from them (MODEL.md §12).

A pack (grain centres, radii, supports, cell thickness) is the data every
layer reads; its generators are ``square`` (the paper's lattice), ``hexagonal``
and ``random`` (a packing procedure); the network's pores are the cells of the
triangulation of its grain centres.
"""
