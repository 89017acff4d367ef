"""JSON Schemas of realim's file formats, loaded with importlib.resources."""

__all__: list[str] = []  # a data package: the *.schema.json files, no modules
