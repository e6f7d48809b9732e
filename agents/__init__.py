"""The MAgarRO agents (Analyst, Model Repository, Blackboard, Master, Render) and the `magarro` command."""
