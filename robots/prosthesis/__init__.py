"""The active transfemoral prosthesis test robot of Bavarsad, August and Gíslason."""
