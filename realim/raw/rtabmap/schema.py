"""rtabmap's SQLite schema, 0.20 column set (what ROS Noetic's 0.20.x and 0.21.x write), and version handling."""

import re
from typing import Final

from realim.errors import ConvertError

__all__ = [
    "NEWER_THAN_SUPPORTED",
    "OLDEST_SUPPORTED",
    "REQUIRED_COLUMNS",
    "RVL_DEFAULT_FROM",
    "SCHEMA_0_20",
    "check_supported",
    "parse_version",
]

# Versions this reader understands: 0.17 added opt_ids/opt_poses; 0.22 changed the column set (depth_confidence).
OLDEST_SUPPORTED: Final = (0, 17, 0)
NEWER_THAN_SUPPORTED: Final = (0, 22, 0)
RVL_DEFAULT_FROM: Final = (0, 21, 10)  # from here rtabmap stores 16-bit depth as RVL unless told .png

# Columns the converter reads, per table; checked with PRAGMA table_info before any query.
REQUIRED_COLUMNS: Final[dict[str, tuple[str, ...]]] = {
    "Admin": ("version", "opt_ids", "opt_poses", "opt_map", "opt_map_x_min", "opt_map_y_min", "opt_map_resolution"),
    "Node": ("id", "map_id", "weight", "stamp", "pose"),
    "Data": ("id", "image", "depth", "calibration", "ground_cells", "obstacle_cells", "cell_size"),
    "Link": ("from_id", "to_id", "type", "transform"),
    "Info": ("parameters",),
}

# The 0.20 tables, columns and triggers. Node.pose is odom <- base; Link.transform is the pose of to_id in
# from_id; Admin.opt_* are written on a clean shutdown only. The Data trigger updates Node, as upstream's does,
# so Data.time_enter stays NULL.
SCHEMA_0_20: Final = """
CREATE TABLE Node (
    id INTEGER NOT NULL, map_id INTEGER NOT NULL, weight INTEGER, stamp FLOAT,
    pose BLOB, ground_truth_pose BLOB, velocity BLOB, label TEXT, gps BLOB, env_sensors BLOB,
    time_enter DATE, PRIMARY KEY (id));
CREATE TABLE Data (
    id INTEGER NOT NULL, image BLOB, depth BLOB, calibration BLOB, scan BLOB, scan_info BLOB,
    ground_cells BLOB, obstacle_cells BLOB, empty_cells BLOB, cell_size FLOAT,
    view_point_x FLOAT, view_point_y FLOAT, view_point_z FLOAT, user_data BLOB, time_enter DATE,
    PRIMARY KEY (id));
CREATE TABLE Link (
    from_id INTEGER NOT NULL, to_id INTEGER NOT NULL, type INTEGER NOT NULL,
    information_matrix BLOB NOT NULL, transform BLOB, user_data BLOB,
    FOREIGN KEY (from_id) REFERENCES Node(id), FOREIGN KEY (to_id) REFERENCES Node(id));
CREATE TABLE Word (
    id INTEGER NOT NULL, descriptor_size INTEGER NOT NULL, descriptor BLOB NOT NULL, time_enter DATE,
    PRIMARY KEY (id));
CREATE TABLE Feature (
    node_id INTEGER NOT NULL, word_id INTEGER NOT NULL, pos_x FLOAT NOT NULL, pos_y FLOAT NOT NULL,
    size INTEGER NOT NULL, dir FLOAT NOT NULL, response FLOAT NOT NULL, octave INTEGER NOT NULL,
    depth_x FLOAT, depth_y FLOAT, depth_z FLOAT, descriptor_size INTEGER, descriptor BLOB,
    FOREIGN KEY (node_id) REFERENCES Node(id));
CREATE TABLE GlobalDescriptor (
    node_id INTEGER NOT NULL, type INTEGER NOT NULL, info BLOB, data BLOB NOT NULL,
    FOREIGN KEY (node_id) REFERENCES Node(id));
CREATE TABLE Info (
    STM_size INTEGER, last_sign_added INTEGER, process_mem_used INTEGER, database_mem_used INTEGER,
    dictionary_size INTEGER, parameters TEXT, time_enter DATE);
CREATE TABLE Statistics (
    id INTEGER NOT NULL, stamp FLOAT, data BLOB, wm_state BLOB, FOREIGN KEY (id) REFERENCES Node(id));
CREATE TABLE Admin (
    version TEXT, preview_image BLOB, opt_cloud BLOB, opt_ids BLOB, opt_poses BLOB, opt_last_localization BLOB,
    opt_polygons_size INTEGER, opt_polygons BLOB, opt_tex_coords BLOB, opt_tex_materials BLOB, opt_map BLOB,
    opt_map_x_min FLOAT, opt_map_y_min FLOAT, opt_map_resolution FLOAT, time_enter DATE);
CREATE TRIGGER insert_Feature BEFORE INSERT ON Feature
    WHEN NOT EXISTS (SELECT Node.id FROM Node WHERE Node.id = NEW.node_id)
    BEGIN SELECT RAISE(ABORT, 'Foreign key constraint failed in Feature table'); END;
CREATE TRIGGER insert_Node_timeEnter AFTER INSERT ON Node
    BEGIN UPDATE Node SET time_enter = DATETIME('NOW') WHERE rowid = new.rowid; END;
CREATE TRIGGER insert_Data_timeEnter AFTER INSERT ON Data
    BEGIN UPDATE Node SET time_enter = DATETIME('NOW') WHERE rowid = new.rowid; END;
CREATE TRIGGER insert_Word_timeEnter AFTER INSERT ON Word
    BEGIN UPDATE Word SET time_enter = DATETIME('NOW') WHERE rowid = new.rowid; END;
CREATE TRIGGER insert_Info_timeEnter AFTER INSERT ON Info
    BEGIN UPDATE Info SET time_enter = DATETIME('NOW') WHERE rowid = new.rowid; END;
CREATE UNIQUE INDEX IDX_Node_id on Node (id);
CREATE INDEX IDX_Feature_node_id on Feature (node_id);
CREATE INDEX IDX_GlobalDescriptor_node_id on GlobalDescriptor (node_id);
CREATE INDEX IDX_Link_from_id on Link (from_id);
CREATE UNIQUE INDEX IDX_node_label on Node (label);
CREATE UNIQUE INDEX IDX_Statistics_id on Statistics (id);
"""

_VERSION = re.compile(r"^(\d+)\.(\d+)\.(\d+)")


def parse_version(text: str | None, where: str) -> tuple[int, int, int]:
    """'0.21.13' (possibly with a suffix) -> (0, 21, 13).

    Raises:
        ConvertError: missing or not a version.
    """
    m = _VERSION.match(text or "")
    if m is None:
        msg = f"{where}: Admin.version {text!r} is not an rtabmap version; is this an rtabmap database?"
        raise ConvertError(msg)
    return int(m.group(1)), int(m.group(2)), int(m.group(3))


def check_supported(version: tuple[int, int, int], where: str) -> None:
    """Refuse schemas this reader does not know, in one line.

    Raises:
        ConvertError: older than 0.17 or 0.22 and newer.
    """
    text = ".".join(map(str, version))
    if version >= NEWER_THAN_SUPPORTED:
        msg = (
            f"{where}: rtabmap database schema {text} is newer than realim reads (0.17-0.21); export it with "
            "an rtabmap 0.21 (Noetic) build, or ask for support of the new schema"
        )
        raise ConvertError(msg)
    if version < OLDEST_SUPPORTED:
        msg = f"{where}: rtabmap database schema {text} is older than realim reads (0.17-0.21); upgrade it with rtabmap"
        raise ConvertError(msg)
