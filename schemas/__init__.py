"""JSON Schemas of realim's file formats, loaded with importlib.resources."""
