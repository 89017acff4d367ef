"""rtabmap databases (schema 0.20, as ROS Noetic writes them): blob codecs, a read-only reader, the writer the
simulator uses, and rtabmap's occupancy-grid model. ../shared/reference/formats.md section 1 lists the facts they
follow.
"""

__all__ = ["codecs", "grid", "reader", "schema", "writer"]
