pub mod ball_in_cup;
