-- 10M iterations of float arithmetic (results exact in float32 and double)
local function run(n)
  local x = 0.0
  local y = 0.0
  local i = 0
  while i < n do
    x = x + 0.5
    y = y * 0.5 + 1.0
    i = i + 1
  end
  return x + y
end
print(string.format("%f", run(10000000)))
