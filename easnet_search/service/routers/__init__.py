"""One router per resource: sub-networks, devices (latency tables), health."""
