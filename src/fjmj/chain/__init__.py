"""Chain dynamics of the arm: what the laws, observers and plants compute M, the bias and
gravity from.

`fjmj.dynamics` is the planar closed form (D, E and the sign terms of the paper's arms);
`spatial` is the general algorithm for any serial chain of revolute joints (CRBA for M, RNEA for
the bias and gravity), which reproduces the closed form on the planar arms
(tests/test_spatial.py) and is the ground the spatial robots of issue 19 stand on.
"""
