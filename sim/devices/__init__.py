"""The devices around the occupant: the belt actuators, the sensors and the pre-crash sensor."""
