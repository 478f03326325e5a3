"""The AI-deck camera link: TCP client, stream decoder and frame validation."""
