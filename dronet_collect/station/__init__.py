"""The collection station: ``dronet-collect collect`` (live link, console, acquisitions)."""
