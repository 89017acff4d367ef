"""rtabmap databases (schemas 0.17 to 0.23; the 0.20, 0.22 and 0.23 column sets written): blob codecs, a
read-only reader, the writer the simulator uses, and rtabmap's occupancy-grid model.
../shared/reference/formats.md section 1 lists the facts they follow.
"""

__all__ = ["codecs", "grid", "reader", "schema", "writer"]
