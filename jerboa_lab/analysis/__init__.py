"""jerboa_lab.analysis: strides, template coordinates, averages, return maps, reports, exports.

Pure array-in/array-out functions with a thin object layer (see docs/analysis.md); nothing heavy
is imported here. Start with :func:`jerboa_lab.analysis.strides.analyze`.
"""
