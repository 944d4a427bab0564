//! Networks for loop-rl (see issue "Networks on candle").
