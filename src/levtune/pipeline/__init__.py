"""The design pipeline: config -> operating point -> parts' designs -> analysed loop."""
