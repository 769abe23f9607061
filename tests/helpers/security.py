"""The shipped secure Zenoh configs and their example credentials (configs/zenoh/)."""

from __future__ import annotations

from tests.helpers.maps import ROOT

ROUTER_JSON5 = ROOT / "configs" / "zenoh" / "secure-router.json5"
CLIENT_JSON5 = ROOT / "configs" / "zenoh" / "secure-client.json5"
CREDENTIALS = ROOT / "configs" / "zenoh" / "credentials.example.txt"
