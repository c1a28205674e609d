"""The synthetic RGB-D benchmark: motion sources, a rich body, a ray-cast depth sensor, scenarios and suites."""
