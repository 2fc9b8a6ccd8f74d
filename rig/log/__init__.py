"""The MCAP contract: the topics, the writer, the reader (with damage recovery), image codecs."""
