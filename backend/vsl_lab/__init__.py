"""VSL Lab application (server, queue, rig drivers); built in later issues."""
