"""The VLM client (Anthropic SDK) shared by the VLM baselines, and its fake transport for tests."""
