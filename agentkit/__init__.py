"""agentkit package."""
