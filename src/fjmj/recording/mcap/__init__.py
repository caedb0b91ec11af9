"""The MCAP format (Foxglove): the recorder (`recorder`), its chunked file writer (`chunks`),
the display blocks (`blocks`), Foxglove's frames and scene (`foxglove`), the protobuf messages
(`messages`) and the reader, integrity checks and recovery (`reader`)."""
