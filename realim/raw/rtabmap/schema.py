"""rtabmap's SQLite schemas (the 0.20, 0.22 and 0.23 column sets) and version handling.

The column sets are upstream's (introlab/rtabmap `corelib/src/resources/DatabaseSchema.sql.in` and
`backward_compatibility/DatabaseSchema_0_20_0.sql`, `_0_22_0.sql`): 0.20.x and 0.21.x (ROS Noetic) write the 0.20
set; 0.22 adds `Data.depth_confidence` (compressData2 of an 8UC1 image, 0 low to 100 high) after `depth`; 0.23 adds
`Admin.dictionary_index` (the serialised FLANN index of the vocabulary) after `opt_map_resolution`. rtabmap picks
the set by `Admin.version` (DBDriverSqlite3.cpp compares with "0.22.0" and "0.23.0"); this reader checks the
columns themselves (`PRAGMA table_info`), so a newer database whose columns are there is read too.
"""

import re
from dataclasses import dataclass
from enum import StrEnum, unique
from typing import Final

from realim.errors import ConvertError

__all__ = [
    "NEWEST_KNOWN",
    "OLDEST_SUPPORTED",
    "OPTIONAL_COLUMNS",
    "REQUIRED_COLUMNS",
    "RVL_DEFAULT_FROM",
    "SCHEMA_0_20",
    "OptionalColumn",
    "SchemaGeneration",
    "parse_version",
    "schema_sql",
    "version_warning",
]

Version = tuple[int, int, int]

OLDEST_SUPPORTED: Final = (0, 17, 0)  # 0.17 added opt_ids / opt_poses
NEWEST_KNOWN: Final = (0, 23, 99)  # newer databases are read with a warning, if their columns are there
RVL_DEFAULT_FROM: Final = (0, 21, 10)  # from here rtabmap stores 16-bit depth as RVL unless told .png


_VERSION = re.compile(r"^(\d+)\.(\d+)\.(\d+)")


def parse_version(text: str | None, where: str) -> Version:
    """'0.21.13' (possibly with a suffix) -> (0, 21, 13).

    Raises:
        ConvertError: missing or not a version.
    """
    m = _VERSION.match(text or "")
    if m is None:
        msg = f"{where}: Admin.version {text!r} is not an rtabmap version; is this an rtabmap database?"
        raise ConvertError(msg)
    return int(m.group(1)), int(m.group(2)), int(m.group(3))


@unique
class SchemaGeneration(StrEnum):
    """rtabmap's column sets, named by the first release that writes each."""

    V0_20 = "0.20.0"  # 0.20.x, 0.21.x (ROS Noetic)
    V0_22 = "0.22.0"  # + Data.depth_confidence
    V0_23 = "0.23.0"  # + Admin.dictionary_index (current, 0.23.8)

    @property
    def version(self) -> Version:
        """(0, 22, 0) etc."""
        return parse_version(self.value, "rtabmap schema")

    @classmethod
    def of(cls, version: Version) -> "SchemaGeneration":
        """The column set a release is read as: the newest generation not after it (0.21.13 -> 0.20); 0.17-0.19
        have the 0.20 columns realim reads (GlobalDescriptor and the like it does not)."""
        return [g for g in cls if g.version <= version][-1] if version >= (0, 20, 0) else cls.V0_20


# Columns the converter cannot do without, per table; a database lacking one is refused, naming it.
REQUIRED_COLUMNS: Final[dict[str, tuple[str, ...]]] = {
    "Admin": ("version",),
    "Node": ("id", "map_id", "weight", "stamp", "pose"),
    "Data": ("id", "depth", "calibration"),
    "Link": ("from_id", "to_id", "type"),
}


@dataclass(frozen=True)
class OptionalColumn:
    """A column the reader uses when it is there; without it the values read as NULL.

    Attributes:
        table: its table.
        name: its name.
        since: first schema that has it: missing from a database of that version or newer is worth a warning.
    """

    table: str
    name: str
    since: Version = OLDEST_SUPPORTED


OPTIONAL_COLUMNS: Final = (
    *(OptionalColumn("Data", c) for c in ("image", "ground_cells", "obstacle_cells", "cell_size")),
    OptionalColumn("Data", "depth_confidence", SchemaGeneration.V0_22.version),
    *(
        OptionalColumn("Admin", c)
        for c in ("opt_ids", "opt_poses", "opt_map", "opt_map_x_min", "opt_map_y_min", "opt_map_resolution")
    ),
    OptionalColumn("Info", "parameters"),
)

# The 0.20 tables (upstream's column order and constraints). Node.pose is odom <- base; Link.transform is the pose
# of to_id in from_id; Admin.opt_* are written on a clean shutdown only.
_TABLES_0_20: Final[dict[str, tuple[str, ...]]] = {
    "Node": (
        "id INTEGER NOT NULL",
        "map_id INTEGER NOT NULL",
        "weight INTEGER",
        "stamp FLOAT",
        "pose BLOB",
        "ground_truth_pose BLOB",
        "velocity BLOB",
        "label TEXT",
        "gps BLOB",
        "env_sensors BLOB",
        "time_enter DATE",
        "PRIMARY KEY (id)",
    ),
    "Data": (
        "id INTEGER NOT NULL",
        "image BLOB",
        "depth BLOB",
        "calibration BLOB",
        "scan BLOB",
        "scan_info BLOB",
        "ground_cells BLOB",
        "obstacle_cells BLOB",
        "empty_cells BLOB",
        "cell_size FLOAT",
        "view_point_x FLOAT",
        "view_point_y FLOAT",
        "view_point_z FLOAT",
        "user_data BLOB",
        "time_enter DATE",
        "PRIMARY KEY (id)",
    ),
    "Link": (
        "from_id INTEGER NOT NULL",
        "to_id INTEGER NOT NULL",
        "type INTEGER NOT NULL",
        "information_matrix BLOB NOT NULL",
        "transform BLOB",
        "user_data BLOB",
        "FOREIGN KEY (from_id) REFERENCES Node(id)",
        "FOREIGN KEY (to_id) REFERENCES Node(id)",
    ),
    "Word": (
        "id INTEGER NOT NULL",
        "descriptor_size INTEGER NOT NULL",
        "descriptor BLOB NOT NULL",
        "time_enter DATE",
        "PRIMARY KEY (id)",
    ),
    "Feature": (
        "node_id INTEGER NOT NULL",
        "word_id INTEGER NOT NULL",
        "pos_x FLOAT NOT NULL",
        "pos_y FLOAT NOT NULL",
        "size INTEGER NOT NULL",
        "dir FLOAT NOT NULL",
        "response FLOAT NOT NULL",
        "octave INTEGER NOT NULL",
        "depth_x FLOAT",
        "depth_y FLOAT",
        "depth_z FLOAT",
        "descriptor_size INTEGER",
        "descriptor BLOB",
        "FOREIGN KEY (node_id) REFERENCES Node(id)",
    ),
    "GlobalDescriptor": (
        "node_id INTEGER NOT NULL",
        "type INTEGER NOT NULL",
        "info BLOB",
        "data BLOB NOT NULL",
        "FOREIGN KEY (node_id) REFERENCES Node(id)",
    ),
    "Info": (
        "STM_size INTEGER",
        "last_sign_added INTEGER",
        "process_mem_used INTEGER",
        "database_mem_used INTEGER",
        "dictionary_size INTEGER",
        "parameters TEXT",
        "time_enter DATE",
    ),
    "Statistics": (
        "id INTEGER NOT NULL",
        "stamp FLOAT",
        "data BLOB",
        "wm_state BLOB",
        "FOREIGN KEY (id) REFERENCES Node(id)",
    ),
    "Admin": (
        "version TEXT",
        "preview_image BLOB",
        "opt_cloud BLOB",
        "opt_ids BLOB",
        "opt_poses BLOB",
        "opt_last_localization BLOB",
        "opt_polygons_size INTEGER",
        "opt_polygons BLOB",
        "opt_tex_coords BLOB",
        "opt_tex_materials BLOB",
        "opt_map BLOB",
        "opt_map_x_min FLOAT",
        "opt_map_y_min FLOAT",
        "opt_map_resolution FLOAT",
        "time_enter DATE",
    ),
}

# What each later generation adds: (table, the column it follows, the new column).
_ADDED: Final[dict[SchemaGeneration, tuple[str, str, str]]] = {
    SchemaGeneration.V0_22: ("Data", "depth BLOB", "depth_confidence BLOB"),
    SchemaGeneration.V0_23: ("Admin", "opt_map_resolution FLOAT", "dictionary_index BLOB"),
}

# Upstream's triggers and indexes (unchanged since 0.20). The Data trigger updates Node, as upstream's does, so
# Data.time_enter stays NULL.
_TRIGGERS_AND_INDEXES: Final = """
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


def schema_sql(generation: SchemaGeneration) -> str:
    """The CREATE statements of a generation's tables, triggers and indexes (without the Admin row)."""
    tables = {name: list(columns) for name, columns in _TABLES_0_20.items()}
    for g, (table, after, column) in _ADDED.items():
        if g.version <= generation.version:
            tables[table].insert(tables[table].index(after) + 1, column)
    creates = "".join(f"CREATE TABLE {name} (\n    {', '.join(cols)});\n" for name, cols in tables.items())
    return creates + _TRIGGERS_AND_INDEXES


SCHEMA_0_20: Final = schema_sql(SchemaGeneration.V0_20)


def version_warning(version: Version, where: str) -> str | None:
    """None for a schema this reader knows (0.17-0.23), a warning for a newer one (read if its columns are there).

    Raises:
        ConvertError: older than 0.17.
    """
    text = ".".join(map(str, version))
    if version < OLDEST_SUPPORTED:
        msg = f"{where}: rtabmap database schema {text} is older than realim reads (0.17-0.23); upgrade it with rtabmap"
        raise ConvertError(msg)
    if version > NEWEST_KNOWN:
        return (
            f"{where}: rtabmap database schema {text} is newer than realim knows (0.17-0.23); read with the 0.23 "
            "columns, which it has: check the outputs"
        )
    return None
