"""rtabmap databases (schema 0.20, as ROS Noetic writes them): blob codecs, a read-only reader, and the writer
the simulator uses. ../shared/reference/formats.md section 1 lists the facts they follow."""
