"""The search mission: a lawnmower plan, a position loop that flies it through the flight core's
attitude setpoints, and the simulated mission that runs camera → detector → geolocation →
sightings and scores them against the placed people."""
