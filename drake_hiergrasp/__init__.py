"""drake_hiergrasp: pre-shaping R2's hand from one RGB-D view with hierarchical CNN features.

Ku, Learned-Miller & Grupen, "Associating Grasp Configurations with Hierarchical Features in
Convolutional Neural Networks", IROS 2017, built as a Drake systems diagram.
"""

__version__ = "0.1.0"
