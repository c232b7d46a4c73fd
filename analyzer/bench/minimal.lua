-- A minimal Wireshark dissector for the bus-servo protocol, for `python -m analyzer.bench`:
-- the least a dissector must do to give the benchmark's five fields (one frame per packet,
-- header, cmd_id, length, servo id, the position of read_position and data_monitor answers,
-- the checksum). No reassembly, no expert info, no other layout: tshark's own floor with Lua.
local proto = Proto("servoshark", "Bus servo protocol (minimal)")
local f_cmd = ProtoField.uint8("servoshark.cmd_id", "Command ID", base.HEX)
local f_servo = ProtoField.uint8("servoshark.servo_id", "Servo ID")
local f_position = ProtoField.int32("servoshark.position", "Position")
local f_ok = ProtoField.bool("servoshark.checksum_ok", "Checksum OK")
proto.fields = {f_cmd, f_servo, f_position, f_ok}

-- Where the position sits in a response's content, by cmd_id: read_position i16, data_monitor i32.
local POSITION = {[0x0A] = {1, 2}, [0x16] = {10, 4}}

function proto.dissector(tvb, pinfo, tree)
    local n = tvb:len()
    if n < 5 then return 0 end
    local length = tvb(3, 1):uint()
    if n < length + 5 then return 0 end
    pinfo.cols.protocol = "servoshark"
    local t = tree:add(proto, tvb(0, length + 5))
    local cmd = tvb(2, 1):uint()
    t:add(f_cmd, tvb(2, 1))
    if length > 0 then t:add(f_servo, tvb(4, 1)) end
    local sum = 0
    for i = 0, length + 3 do sum = sum + tvb(i, 1):uint() end
    t:add(f_ok, sum % 256 == tvb(length + 4, 1):uint())
    local pos = POSITION[cmd]
    if tvb(0, 1):uint() == 0x05 and pos ~= nil and length >= pos[1] + pos[2] then
        t:add_le(f_position, tvb(4 + pos[1], pos[2]))
    end
    return length + 5
end

DissectorTable.get("wtap_encap"):add(45, proto) -- WTAP_ENCAP_USER0, pcapng link type 147
