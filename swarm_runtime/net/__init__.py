"""The network: Zenoh sessions and the metered bus (transport), byte metering, and
certificates, TLS and access control (security). Only transport imports Zenoh."""
