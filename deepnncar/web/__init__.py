"""The car's web dashboard (docs/web.md): watch and drive the car from a browser; replays of recorded runs."""
