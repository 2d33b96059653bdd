"""
ROS-free core of wmr_formation_ros: the paper's mathematics as vectorized numpy.

Every array that describes robots is shaped ``(N, ...)`` for a team of N robots, so
the same code steps one follower inside a ROS node or thousands offline.  Equation
numbers refer to ``shared/paper/hgo-nn-formation-control.md``.  Nothing in this
package imports ROS.
"""
