"""The wire: every message's declaration, its encodings, the compact number formats and
the key expressions. Pure (msgpack and numpy): no Zenoh."""
