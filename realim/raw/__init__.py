"""The raw-format layer: what robot recordings are made of, for both the simulator that writes them and the
converters that read them (neither imports the other). Rig profiles (rigs/*.yaml), ROS message types and
typestores, bag and MCAP readers, rtabmap's schema, blob codecs, reader, writer and occupancy-grid model, and
`realim inspect`. docs/convert.md and ../shared/reference/formats.md describe the formats.
"""

__all__ = ["bags", "inspect", "rig", "rosmsgs", "rtabmap"]
