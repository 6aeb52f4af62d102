"""Generated protobuf code for the ``finemotion`` API (see proto/)."""
