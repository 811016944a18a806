"""Config text shared by tests: the spring and creep element pair of the tests' creep chains
(a linear spring and a fractional creep element of order 1/2 on every link, arms 0.5)."""

SPRING_AND_CREEP = """\
[[element]]
kind = "spring"
arm = 0.5
stiffness = 2.0
[[element]]
kind = "creep"
arm = 0.5
c0 = 0.5
c_alpha = 1.0
alpha = 0.5
"""
